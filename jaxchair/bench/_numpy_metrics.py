"""The NumPy baseline's metrics, accumulated step by step as `jaxchair.sim._metrics` does
(`metrics_init`, `metrics_update`, `metrics_finalize`), over a batch of scenarios: the same
alive masking, freezing at the fall and finite-sample rule, in the same order of operations."""

from __future__ import annotations

from typing import Any

import numpy as np

from jaxchair.sim import ACCUMULATED_NAMES, METRIC_NAMES, SimConfig, verdict_margins

State = list[np.ndarray]  # [q_0, .., q_{n-1}, dq_0, .., dq_{n-1}], each of shape (n_scenarios,)
Accumulator = dict[str, np.ndarray]  # running sums and extrema, as `MetricsAccumulator`

_SUMS = ("sum_sq_speed_error", "n_samples", "energy_w", "energy_p")
_PEAKS = ("peak_abs_tau_w", "peak_abs_tau_p", "peak_abs_power_w", "peak_abs_power_p")


def metrics_init(x: State, n_dof: int) -> Accumulator:
    """The accumulator of runs starting at `x` (its dtype is kept)."""
    zero = np.zeros_like(x[0])
    return {
        "alive": np.ones(zero.shape, dtype=bool),
        "diverged": np.zeros(zero.shape, dtype=bool),
        "t_fall": zero + np.nan,
        "max_abs_theta_b": np.abs(x[0]),
        "max_abs_theta_p": np.abs(x[2]) if n_dof == 3 else zero.copy(),
        "last_unsettled_t": zero.copy(),
        **{name: zero.copy() for name in _SUMS},
        **{name: zero.copy() for name in _PEAKS},
        "min_abs_det": zero + np.inf,
    }


def metrics_update(
    acc: Accumulator,
    t: np.ndarray,
    x: State,
    torques: tuple[np.ndarray, ...],
    det: np.ndarray | None,
    x_next: State,
    omega_d: np.ndarray,
    config: SimConfig,
) -> tuple[Accumulator, np.ndarray]:
    """Fold one step (sample at `t`, held `torques`, QSMC's `det` or None, result `x_next`)
    into `acc`. Returns the new accumulator and `keep`: where `x_next` is to be kept (not
    after a fall or a divergence, so that the run is frozen at its last finite state)."""
    n = len(x) // 2
    alive = acc["alive"]
    finite = np.isfinite(x_next[0])
    for xi in x_next[1:]:
        finite &= np.isfinite(xi)
    abs_b_next = np.abs(x_next[0])
    fell_now = alive & (~finite | (abs_b_next >= config.theta_fall))
    zero = np.zeros_like(x[0])
    tau_w = torques[0]
    tau_p = torques[1] if len(torques) > 1 else zero
    power_w = tau_w * x[n + 1]
    power_p = tau_p * (x[n + 2] if n == 3 else zero)
    # A sample counts only while the run is alive and what it measured is finite.
    sample = (
        alive
        & np.isfinite(tau_w)
        & np.isfinite(tau_p)
        & np.isfinite(power_w)
        & np.isfinite(power_p)
    )
    visit = alive & finite  # the state after the step counts for max |θ| only if finite
    t_next = t + config.dt  # the library adds a Python float (weakly typed) here
    new = dict(acc)
    new["diverged"] = acc["diverged"] | (alive & ~finite)
    new["t_fall"] = np.where(fell_now, t_next, acc["t_fall"])
    new["max_abs_theta_b"] = _where_max(visit, acc["max_abs_theta_b"], abs_b_next)
    if n == 3:
        new["max_abs_theta_p"] = _where_max(visit, acc["max_abs_theta_p"], np.abs(x_next[2]))
    new["last_unsettled_t"] = np.where(
        visit & (abs_b_next > config.balance_theta_b), t_next, acc["last_unsettled_t"]
    )
    increments = (
        (x[n + 1] - omega_d) ** 2,
        1.0,
        np.abs(power_w) * config.dt,
        np.abs(power_p) * config.dt,
    )
    for name, value in zip(_SUMS, increments, strict=True):
        new[name] = np.where(sample, acc[name] + value, acc[name])
    for name, value in zip(_PEAKS, (tau_w, tau_p, power_w, power_p), strict=True):
        new[name] = _where_max(sample, acc[name], np.abs(value))
    if det is not None:
        new["min_abs_det"] = np.where(
            alive & np.isfinite(det),
            np.minimum(acc["min_abs_det"], np.abs(det)),
            acc["min_abs_det"],
        )
    new["alive"] = alive & ~fell_now
    return new, visit


def _where_max(mask: np.ndarray, old: np.ndarray, value: np.ndarray) -> np.ndarray:
    return np.where(mask, np.maximum(old, value), old)


def metrics_finalize(
    acc: Accumulator, x: State, omega_d: np.ndarray, config: SimConfig
) -> dict[str, np.ndarray]:
    """SPEC's metrics from the accumulator and the runs' last (kept) states, name -> array,
    in `METRIC_NAMES` order."""
    n = len(x) // 2
    fell = ~acc["alive"]
    overrun = acc["max_abs_theta_p"] > config.theta_p_max
    final_b, final_db, final_dw = x[0], x[n], x[n + 1]
    balanced = (
        ~fell
        & (np.abs(final_b) < config.balance_theta_b)
        & (np.abs(final_db) < config.balance_dtheta_b)
        & ~overrun
    )
    n_samples = np.maximum(acc["n_samples"], 1.0)
    out: dict[str, Any] = {
        "fell": fell,
        "diverged": acc["diverged"],
        "balanced": balanced,
        "pendulum_overrun": overrun,
        "t_fall": acc["t_fall"],
        "max_abs_theta_b": acc["max_abs_theta_b"],
        "max_abs_theta_p": acc["max_abs_theta_p"],
        "final_theta_b": final_b,
        "final_dtheta_b": final_db,
        "final_dtheta_w": final_dw,
        "final_speed_error": final_dw - omega_d,
        "rms_speed_error": np.sqrt(acc["sum_sq_speed_error"] / n_samples),
        "settling_time": acc["last_unsettled_t"],
        **{name: acc[name] for name in _PEAKS},
        "energy_w": acc["energy_w"],
        "energy_p": acc["energy_p"],
        "min_abs_det": np.where(np.isinf(acc["min_abs_det"]), np.nan, acc["min_abs_det"]),
        "saturated_fraction": np.zeros_like(acc["energy_w"]),  # no torque limits here
    }
    assert tuple(out) == ACCUMULATED_NAMES
    return with_verdicts(out, omega_d, config)


def with_verdicts(
    out: dict[str, Any], omega_d: np.ndarray, config: SimConfig
) -> dict[str, np.ndarray]:
    """The accumulated metrics `out` with SPEC's judged ones (`tracking`, the margins)
    added by the library's definitions, in `METRIC_NAMES` order; the peers have no torque
    limits and no invalid inputs."""
    judged = verdict_margins(
        out["fell"],
        out["diverged"],
        out["max_abs_theta_b"],
        out["max_abs_theta_p"],
        out["final_theta_b"],
        out["final_dtheta_b"],
        out["final_speed_error"],
        omega_d,
        np.zeros_like(out["energy_w"]),
        config,
        xp=np,
    )
    judged["invalid_input"] = np.zeros_like(out["fell"])
    full = {**out, **{k: v for k, v in judged.items() if k not in out}}
    return {k: np.asarray(full[k]) for k in METRIC_NAMES}
