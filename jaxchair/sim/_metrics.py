"""The outcome of a run (SPEC, "Outcome of a run"), accumulated step by step.

`metrics_init`, `metrics_update`, `metrics_finalize` are the pure functions a scan carries;
nothing about the trajectory needs storing. Peaks and energies are taken at the controller's
sample instants (the held torque times the state at the step's start), only over steps
taken before a fall, so a fallen or diverged scenario never pollutes its own numbers, and
never another's.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
from jax import Array

from jaxchair._pytree import as_dict, pytree_dataclass
from jaxchair.physics._model import ChairState
from jaxchair.sim._config import SimConfig


@pytree_dataclass
class Metrics:
    """SPEC's outcome of one run; names are used everywhere (JSON, datasets).

    Arguments:
    - `fell`: |θ_b| reached `theta_fall` or the state stopped being finite.
    - `diverged`: the state became non-finite (the run is frozen at its last finite state).
    - `balanced`: not fell, final |θ_b| and |θ̇_b| within the balance band, and (pendulum)
      no `pendulum_overrun`.
    - `pendulum_overrun`: max |θ_p| exceeded `theta_p_max`.
    - `t_fall`: time of the fall (NaN if never).
    - `max_abs_theta_b`, `max_abs_theta_p`: over the states visited before a fall.
    - `final_theta_b`, `final_dtheta_b`, `final_dtheta_w`, `final_speed_error` (θ̇_w − ω_d):
      at the end (at the fall for a fallen run).
    - `rms_speed_error`: RMS of θ̇_w − ω_d over the sample instants.
    - `settling_time`: last time |θ_b| exceeded `balance_theta_b`.
    - `peak_abs_tau_w`, `peak_abs_tau_p`, `peak_abs_power_w`, `peak_abs_power_p`: peaks of
      the held torques and of P = τ θ̇ at the sample instants. With actuator limits or lag
      (`Actuators`) these are of the torque *applied* to the plant (after saturation and
      lag), not of the controller's command.
    - `energy_w`, `energy_p`: ∫|P_w| dt, ∫|P_p| dt.
    - `min_abs_det`: smallest |det| of QSMC's decoupling matrix (NaN where not applicable).
    - `saturated_fraction`: fraction of the control instants before a fall at which any
      commanded torque exceeded its limit (`Actuators`); 0 without limits.
    """

    fell: Any
    diverged: Any
    balanced: Any
    pendulum_overrun: Any
    t_fall: Any
    max_abs_theta_b: Any
    max_abs_theta_p: Any
    final_theta_b: Any
    final_dtheta_b: Any
    final_dtheta_w: Any
    final_speed_error: Any
    rms_speed_error: Any
    settling_time: Any
    peak_abs_tau_w: Any
    peak_abs_tau_p: Any
    peak_abs_power_w: Any
    peak_abs_power_p: Any
    energy_w: Any
    energy_p: Any
    min_abs_det: Any
    saturated_fraction: Any


METRIC_NAMES: tuple[str, ...] = tuple(Metrics.__dataclass_fields__)
"""The names of the `Metrics` fields, in order: the variables of every sweep dataset."""

# What each metric is, for self-describing files (CF conventions: `units` in UDUNITS
# spelling, a `long_name`; the booleans are CF flags, 0/1 with `flag_meanings` and no
# units). A decoupling determinant is of the 2x2 block of M̂⁻¹ (entries in kg⁻¹ m⁻²).
METRIC_UNITS: dict[str, str] = {
    "t_fall": "s",
    "max_abs_theta_b": "rad",
    "max_abs_theta_p": "rad",
    "final_theta_b": "rad",
    "final_dtheta_b": "rad/s",
    "final_dtheta_w": "rad/s",
    "final_speed_error": "rad/s",
    "rms_speed_error": "rad/s",
    "settling_time": "s",
    "peak_abs_tau_w": "N m",
    "peak_abs_tau_p": "N m",
    "peak_abs_power_w": "W",
    "peak_abs_power_p": "W",
    "energy_w": "J",
    "energy_p": "J",
    "min_abs_det": "kg-2 m-4",
    "saturated_fraction": "1",
}
METRIC_FLAG_MEANINGS: dict[str, str] = {
    "fell": "upright fell",
    "diverged": "finite diverged",
    "balanced": "not_balanced balanced",
    "pendulum_overrun": "within_range overrun",
}
"""The boolean metrics: the CF `flag_meanings` of their values 0 (false) and 1 (true)."""
METRIC_LONG_NAMES: dict[str, str] = {
    "fell": "fell: |θ_b| reached theta_fall or the state stopped being finite",
    "diverged": "diverged: the state became non-finite (frozen at its last finite state)",
    "balanced": "balanced: upright, |θ_b| and |θ̇_b| within the balance band at the end, "
    "pendulum within its range",
    "pendulum_overrun": "pendulum overrun: max |θ_p| exceeded theta_p_max",
    "t_fall": "time of the fall (missing where the run did not fall)",
    "max_abs_theta_b": "max |θ_b|, body pitch, before a fall",
    "max_abs_theta_p": "max |θ_p|, pendulum angle, before a fall",
    "final_theta_b": "body pitch θ_b at the end (at the fall if it fell)",
    "final_dtheta_b": "body pitch rate θ̇_b at the end (at the fall if it fell)",
    "final_dtheta_w": "wheel speed θ̇_w at the end (at the fall if it fell)",
    "final_speed_error": "wheel-speed error θ̇_w − ω_d at the end (at the fall if it fell)",
    "rms_speed_error": "RMS of the wheel-speed error θ̇_w − ω_d over the sample instants",
    "settling_time": "last time |θ_b| exceeded the balance band",
    "peak_abs_tau_w": "peak |τ_w|, wheel torque applied, at the sample instants",
    "peak_abs_tau_p": "peak |τ_p|, pendulum torque applied, at the sample instants",
    "peak_abs_power_w": "peak |P_w| = |τ_w θ̇_w|, wheel power, at the sample instants",
    "peak_abs_power_p": "peak |P_p| = |τ_p θ̇_p|, pendulum power, at the sample instants",
    "energy_w": "wheel energy ∫|P_w| dt",
    "energy_p": "pendulum energy ∫|P_p| dt",
    "min_abs_det": "min |det| of QSMC's decoupling matrix (missing where not QSMC)",
    "saturated_fraction": "fraction of the control instants at which a commanded torque "
    "exceeded its limit",
}
METRIC_NAN_MISSING: frozenset[str] = frozenset({"t_fall", "min_abs_det"})
"""The metrics in which NaN means "none" (never fell; no decoupling matrix): in files NaN is
their CF `_FillValue`, a missing value. The others are numbers (a fallen or diverged run is
frozen at a finite state), so their files declare no missing values."""


@pytree_dataclass
class MetricsAccumulator:
    """Running sums and extrema carried through the scan."""

    alive: Any
    diverged: Any
    t_fall: Any
    max_abs_theta_b: Any
    max_abs_theta_p: Any
    last_unsettled_t: Any
    sum_sq_speed_error: Any
    n_samples: Any
    peak_abs_tau_w: Any
    peak_abs_tau_p: Any
    peak_abs_power_w: Any
    peak_abs_power_p: Any
    energy_w: Any
    energy_p: Any
    min_abs_det: Any
    n_control: Any
    n_saturated: Any


def _theta_p(state: ChairState) -> Array:
    return state.q[2] if state.q.shape[-1] > 2 else jnp.zeros_like(state.q[0])


def _entry(x: Array, i: int) -> Array:
    return x[i] if x.shape[-1] > i else jnp.zeros_like(x[0])


def metrics_init(state: ChairState, config: SimConfig) -> MetricsAccumulator:
    """Accumulator for a run starting at `state` (its dtype is kept)."""
    zero = jnp.zeros_like(state.q[0])
    abs_b = jnp.abs(state.q[0])
    return MetricsAccumulator(
        alive=jnp.array(True),
        diverged=jnp.array(False),
        t_fall=zero + jnp.nan,
        max_abs_theta_b=abs_b,
        max_abs_theta_p=jnp.abs(_theta_p(state)),
        last_unsettled_t=zero,
        sum_sq_speed_error=zero,
        n_samples=zero,
        peak_abs_tau_w=zero,
        peak_abs_tau_p=zero,
        peak_abs_power_w=zero,
        peak_abs_power_p=zero,
        energy_w=zero,
        energy_p=zero,
        min_abs_det=zero + jnp.inf,
        n_control=zero,
        n_saturated=zero,
    )


def metrics_update(
    acc: MetricsAccumulator,
    t: Array,
    state: ChairState,
    torques: Array,
    diagnostics: dict,
    next_state: ChairState,
    omega_d: Array,
    config: SimConfig,
    saturated: tuple[Array, Array] | None = None,
) -> tuple[MetricsAccumulator, Array]:
    """Fold one step (sample at `t`, held `torques`, result `next_state`) into `acc`.

    `saturated`: `(control_instant, exceeded)` where the actuators have limits: whether
    the controller ran at this step, and whether its command exceeded a limit. `None`:
    no limits (the counters stay at zero, at no cost).

    Returns the new accumulator and `keep`: whether `next_state` is to be kept (false once
    the run has diverged, so the caller freezes it at its last finite state).
    """
    alive = acc.alive
    dt = config.dt
    finite = jnp.all(jnp.isfinite(next_state.q)) & jnp.all(jnp.isfinite(next_state.dq))
    abs_b_next = jnp.abs(next_state.q[0])
    fell_now = alive & (~finite | (abs_b_next >= config.theta_fall))

    tau_w, tau_p = _entry(torques, 0), _entry(torques, 1)
    power_w = tau_w * state.dq[1]
    power_p = tau_p * _entry(state.dq, 2)
    speed_error = state.dq[1] - omega_d

    # A sample counts only while the run is alive and what it measured is finite: the
    # torque that sends a run to inf is not a number to report, only the divergence is.
    sample = (
        alive
        & jnp.isfinite(tau_w)
        & jnp.isfinite(tau_p)
        & jnp.isfinite(power_w)
        & jnp.isfinite(power_p)
    )

    def peak(old: Array, value: Array) -> Array:
        return jnp.where(sample, jnp.maximum(old, jnp.abs(value)), old)

    def total(old: Array, value: Array) -> Array:
        return jnp.where(sample, old + value, old)

    # The state after the step counts for max |θ| only if it is finite.
    visit = alive & finite
    det = diagnostics.get("decoupling_det")
    t_next = t + dt
    n_control, n_saturated = acc.n_control, acc.n_saturated
    if saturated is not None:
        control_instant, exceeded = saturated
        counted = alive & control_instant
        n_control = jnp.where(counted, n_control + 1.0, n_control)
        n_saturated = jnp.where(counted & exceeded, n_saturated + 1.0, n_saturated)
    new = MetricsAccumulator(
        alive=alive & ~fell_now,
        diverged=acc.diverged | (alive & ~finite),
        t_fall=jnp.where(fell_now, t_next, acc.t_fall),
        max_abs_theta_b=jnp.where(
            visit, jnp.maximum(acc.max_abs_theta_b, abs_b_next), acc.max_abs_theta_b
        ),
        max_abs_theta_p=jnp.where(
            visit,
            jnp.maximum(acc.max_abs_theta_p, jnp.abs(_theta_p(next_state))),
            acc.max_abs_theta_p,
        ),
        last_unsettled_t=jnp.where(
            visit & (abs_b_next > config.balance_theta_b), t_next, acc.last_unsettled_t
        ),
        sum_sq_speed_error=total(acc.sum_sq_speed_error, speed_error**2),
        n_samples=total(acc.n_samples, 1.0),
        peak_abs_tau_w=peak(acc.peak_abs_tau_w, tau_w),
        peak_abs_tau_p=peak(acc.peak_abs_tau_p, tau_p),
        peak_abs_power_w=peak(acc.peak_abs_power_w, power_w),
        peak_abs_power_p=peak(acc.peak_abs_power_p, power_p),
        energy_w=total(acc.energy_w, jnp.abs(power_w) * dt),
        energy_p=total(acc.energy_p, jnp.abs(power_p) * dt),
        min_abs_det=acc.min_abs_det
        if det is None
        else jnp.where(
            alive & jnp.isfinite(det), jnp.minimum(acc.min_abs_det, jnp.abs(det)), acc.min_abs_det
        ),
        n_control=n_control,
        n_saturated=n_saturated,
    )
    return new, visit


def metrics_finalize(
    acc: MetricsAccumulator, final_state: ChairState, omega_d: Array, config: SimConfig
) -> Metrics:
    """The SPEC outcome from the accumulator and the run's last (kept) state."""
    fell = ~acc.alive
    overrun = acc.max_abs_theta_p > config.theta_p_max
    final_b, final_db = final_state.q[0], final_state.dq[0]
    balanced = (
        ~fell
        & (jnp.abs(final_b) < config.balance_theta_b)
        & (jnp.abs(final_db) < config.balance_dtheta_b)
        & ~overrun
    )
    n = jnp.maximum(acc.n_samples, 1.0)
    return Metrics(
        fell=fell,
        diverged=acc.diverged,
        balanced=balanced,
        pendulum_overrun=overrun,
        t_fall=acc.t_fall,
        max_abs_theta_b=acc.max_abs_theta_b,
        max_abs_theta_p=acc.max_abs_theta_p,
        final_theta_b=final_b,
        final_dtheta_b=final_db,
        final_dtheta_w=final_state.dq[1],
        final_speed_error=final_state.dq[1] - omega_d,
        rms_speed_error=jnp.sqrt(acc.sum_sq_speed_error / n),
        settling_time=acc.last_unsettled_t,
        peak_abs_tau_w=acc.peak_abs_tau_w,
        peak_abs_tau_p=acc.peak_abs_tau_p,
        peak_abs_power_w=acc.peak_abs_power_w,
        peak_abs_power_p=acc.peak_abs_power_p,
        energy_w=acc.energy_w,
        energy_p=acc.energy_p,
        min_abs_det=jnp.where(jnp.isinf(acc.min_abs_det), jnp.nan, acc.min_abs_det),
        saturated_fraction=acc.n_saturated / jnp.maximum(acc.n_control, 1.0),
    )


def metrics_to_python(metrics: Metrics) -> dict[str, Any]:
    """Metrics of one run as plain Python values (bool / float; NaN stays NaN)."""
    out: dict[str, Any] = {}
    for name, value in as_dict(metrics).items():
        arr = jnp.asarray(value)
        out[name] = bool(arr) if arr.dtype == jnp.bool_ else float(arr)
    return out
