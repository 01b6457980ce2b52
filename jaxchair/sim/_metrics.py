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
from jaxchair.physics import ChairState
from jaxchair.sim._config import SimConfig


@pytree_dataclass
class Metrics:
    """SPEC's outcome of one run; names are used everywhere (JSON, datasets).

    Arguments:
    - `fell`: |θ_b| reached `theta_fall` or the state stopped being finite.
    - `diverged`: the state became non-finite (the run is frozen at its last finite state).
    - `balanced`: not fell, final |θ_b| and |θ̇_b| within the balance band, and (pendulum)
      no `pendulum_overrun`.
    - `tracking`: balanced, and the chair does the job it was given: at the end
      |θ̇_w − ω_d| ≤ `TRACKING_REL` |ω_d| + `TRACKING_ABS` (SPEC). Upright is not safe if
      the chair races off.
    - `pendulum_overrun`: max |θ_p| exceeded `theta_p_max`.
    - `invalid_input`: the run's inputs are not a physical chair (a non-positive mass, a
      negative gain, inverted torque limits, a push shorter than `dt`, ...), found where
      the inputs were traced under `jit` / `vmap` and so could not be refused up front.
      Every other boolean is then false and every number NaN: no verdict is given.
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
    - `margin_fall`, `margin_balanced`, `margin_tracking`, `margin_pendulum`,
      `margin_torque`: each verdict's continuous margin, dimensionless (a fraction of its
      threshold), positive where the verdict holds and negative where it fails, so its sign
      is the verdict (`verdict_margins`). The limit states of reliability analysis and the
      quantities a boundary search can bisect.
    """

    fell: Any
    diverged: Any
    balanced: Any
    tracking: Any
    pendulum_overrun: Any
    invalid_input: Any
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
    margin_fall: Any
    margin_balanced: Any
    margin_tracking: Any
    margin_pendulum: Any
    margin_torque: Any


TRACKING_REL = 0.1
"""`tracking`'s speed band, relative part: |θ̇_w − ω_d| ≤ 0.1 |ω_d| + 0.5 rad/s (SPEC)."""
TRACKING_ABS = 0.5
"""`tracking`'s speed band, absolute part in rad/s (about 0.13 m/s at standstill)."""

VERDICT_NAMES: tuple[str, ...] = (
    "tracking",
    "invalid_input",
    "margin_fall",
    "margin_balanced",
    "margin_tracking",
    "margin_pendulum",
    "margin_torque",
)
"""The metrics judged from the others (`verdict_margins`) rather than accumulated over a
run: every implementation that computes the rest (the bench's NumPy and numba peers) gets
these from the same definitions."""

METRIC_NAMES: tuple[str, ...] = tuple(Metrics.__dataclass_fields__)
"""The names of the `Metrics` fields, in order: the variables of every sweep dataset."""
ACCUMULATED_NAMES: tuple[str, ...] = tuple(n for n in METRIC_NAMES if n not in VERDICT_NAMES)
"""The metrics a run accumulates (the rest are `verdict_margins` of these), in order."""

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
    "margin_fall": "1",
    "margin_balanced": "1",
    "margin_tracking": "1",
    "margin_pendulum": "1",
    "margin_torque": "1",
}
METRIC_FLAG_MEANINGS: dict[str, str] = {
    "fell": "upright fell",
    "diverged": "finite diverged",
    "balanced": "not_balanced balanced",
    "tracking": "not_tracking tracking",
    "pendulum_overrun": "within_range overrun",
    "invalid_input": "valid invalid",
}
"""The boolean metrics: the CF `flag_meanings` of their values 0 (false) and 1 (true)."""
METRIC_LONG_NAMES: dict[str, str] = {
    "fell": "fell: |θ_b| reached theta_fall or the state stopped being finite",
    "diverged": "diverged: the state became non-finite (frozen at its last finite state)",
    "balanced": "balanced: upright, |θ_b| and |θ̇_b| within the balance band at the end, "
    "pendulum within its range",
    "tracking": "tracking: balanced, and |θ̇_w − ω_d| ≤ 0.1 |ω_d| + 0.5 rad/s at the end",
    "pendulum_overrun": "pendulum overrun: max |θ_p| exceeded theta_p_max",
    "invalid_input": "invalid input: not a physical chair (no verdict; numbers missing)",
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
    "margin_fall": "fall margin 1 − max|θ_b| / theta_fall (−1 if diverged); > 0: did not fall",
    "margin_balanced": "balance margin: the least of the fall and pendulum margins and "
    "1 − |θ_b(T)| / band, 1 − |θ̇_b(T)| / band; > 0: balanced",
    "margin_tracking": "tracking margin: the least of the balance margin and "
    "1 − |θ̇_w − ω_d| / (0.1 |ω_d| + 0.5 rad/s) at the end; >= 0: tracking",
    "margin_pendulum": "pendulum-range margin 1 − max|θ_p| / theta_p_max; >= 0: within range",
    "margin_torque": "torque-limit margin 1 − peak |τ_cmd| / τ_max over the commanded "
    "torques (1 without limits); >= 0: never exceeded a limit",
}
METRIC_NAN_MISSING: frozenset[str] = frozenset({"t_fall", "min_abs_det"})
"""The metrics in which NaN means "none" (never fell; no decoupling matrix): in files NaN is
their CF `_FillValue`, a missing value. The others are numbers (a fallen or diverged run is
frozen at a finite state), so their files declare no missing values. (An `invalid_input`
run, all NaN, comes only from traced inputs: studies refuse such inputs before a run.)"""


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
    peak_command_ratio: Any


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
        peak_command_ratio=zero,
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

    `saturated`: `(control_instant, exceeded, ratio)` where the actuators have limits:
    whether the controller ran at this step, whether its command exceeded a limit, and the
    command's largest |τ_cmd| / τ_max. `None`: no limits (the counters stay at zero, at no
    cost).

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
    peak_ratio = acc.peak_command_ratio
    if saturated is not None:
        control_instant, exceeded, ratio = saturated
        counted = alive & control_instant
        n_control = jnp.where(counted, n_control + 1.0, n_control)
        n_saturated = jnp.where(counted & exceeded, n_saturated + 1.0, n_saturated)
        peak_ratio = jnp.where(
            counted & jnp.isfinite(ratio), jnp.maximum(peak_ratio, ratio), peak_ratio
        )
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
        peak_command_ratio=peak_ratio,
    )
    return new, visit


def verdict_margins(
    fell: Any,
    diverged: Any,
    max_abs_theta_b: Any,
    max_abs_theta_p: Any,
    final_theta_b: Any,
    final_dtheta_b: Any,
    final_speed_error: Any,
    omega_d: Any,
    peak_command_ratio: Any,
    config: SimConfig,
    xp: Any = jnp,
) -> dict[str, Any]:
    """Each verdict's margin, and `balanced` and `tracking` read from them (SPEC).

    A margin is the verdict's distance to its threshold as a fraction of the threshold:
    positive where the verdict holds, negative where it fails. Where SPEC's test is strict
    (`<`: fall angle, balance band) the boundary itself, margin 0, fails; where it is `≤`
    (speed band, pendulum range, torque limit) margin 0 holds. A compound verdict's margin
    is the least of its parts', so its sign is still the verdict. `xp`: `jax.numpy`, or
    `numpy` for the bench's peers.

    Arguments:
    - `fell`, `diverged`, ...: the run's accumulated outcome (`Metrics`' fields).
    - `omega_d`: the commanded wheel speed (rad/s).
    - `peak_command_ratio`: the largest |τ_cmd| / τ_max at a control instant (0 without
      limits).
    - `config`: the thresholds.
    """
    # A diverged run has no last pitch to measure: its fall margin is −1 (fell, by far).
    margin_fall = xp.where(diverged, -1.0, 1.0 - max_abs_theta_b / config.theta_fall)
    margin_pendulum = 1.0 - max_abs_theta_p / config.theta_p_max
    band = xp.minimum(
        1.0 - xp.abs(final_theta_b) / config.balance_theta_b,
        1.0 - xp.abs(final_dtheta_b) / config.balance_dtheta_b,
    )
    margin_balanced = xp.minimum(xp.minimum(margin_fall, margin_pendulum), band)
    speed_band = TRACKING_REL * xp.abs(omega_d) + TRACKING_ABS
    margin_speed = 1.0 - xp.abs(final_speed_error) / speed_band
    balanced = (
        ~fell
        & (xp.abs(final_theta_b) < config.balance_theta_b)
        & (xp.abs(final_dtheta_b) < config.balance_dtheta_b)
        & ~(max_abs_theta_p > config.theta_p_max)
    )
    return {
        "balanced": balanced,
        "tracking": balanced & (xp.abs(final_speed_error) <= speed_band),
        "margin_fall": margin_fall,
        "margin_balanced": margin_balanced,
        "margin_tracking": xp.minimum(margin_balanced, margin_speed),
        "margin_pendulum": margin_pendulum,
        "margin_torque": 1.0 - peak_command_ratio,
    }


def metrics_finalize(
    acc: MetricsAccumulator,
    final_state: ChairState,
    omega_d: Array,
    config: SimConfig,
    invalid: Array | None = None,
) -> Metrics:
    """The SPEC outcome from the accumulator and the run's last (kept) state.

    `invalid`: whether the run's inputs are not a physical chair (`input_validity`); where
    true, every boolean but `invalid_input` is false and every number NaN."""
    fell = ~acc.alive
    overrun = acc.max_abs_theta_p > config.theta_p_max
    final_b, final_db = final_state.q[0], final_state.dq[0]
    speed_error = final_state.dq[1] - omega_d
    judged = verdict_margins(
        fell,
        acc.diverged,
        acc.max_abs_theta_b,
        acc.max_abs_theta_p,
        final_b,
        final_db,
        speed_error,
        omega_d,
        acc.peak_command_ratio,
        config,
    )
    n = jnp.maximum(acc.n_samples, 1.0)
    metrics = Metrics(
        fell=fell,
        diverged=acc.diverged,
        balanced=judged["balanced"],
        tracking=judged["tracking"],
        pendulum_overrun=overrun,
        invalid_input=jnp.zeros_like(fell),
        t_fall=acc.t_fall,
        max_abs_theta_b=acc.max_abs_theta_b,
        max_abs_theta_p=acc.max_abs_theta_p,
        final_theta_b=final_b,
        final_dtheta_b=final_db,
        final_dtheta_w=final_state.dq[1],
        final_speed_error=speed_error,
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
        **{k: v for k, v in judged.items() if k.startswith("margin_")},
    )
    return metrics if invalid is None else void_invalid(metrics, invalid)


def void_invalid(metrics: Metrics, invalid: Array) -> Metrics:
    """`metrics` with no verdict where `invalid`: booleans false (but `invalid_input`),
    numbers NaN. Elementwise, so under `vmap` only the invalid scenarios are voided."""
    out = {}
    for name, value in as_dict(metrics).items():
        value = jnp.asarray(value)
        if name == "invalid_input":
            out[name] = value | invalid
        elif value.dtype == jnp.bool_:
            out[name] = value & ~invalid
        else:
            out[name] = jnp.where(invalid, jnp.nan, value)
    return Metrics(**out)


def metrics_to_python(metrics: Metrics) -> dict[str, Any]:
    """Metrics of one run as plain Python values (bool / float; NaN stays NaN)."""
    out: dict[str, Any] = {}
    for name, value in as_dict(metrics).items():
        arr = jnp.asarray(value)
        out[name] = bool(arr) if arr.dtype == jnp.bool_ else float(arr)
    return out
