"""The objective: what one run costs, its SPEC metrics, and the verdict a tuning aims for.

`TuneObjective` holds the weights and limits; `scenario_cost` integrates `running_cost`
over a run as a `lax.scan` of checkpointed segments of the closed loop (a 20 s, 1 kHz
gradient keeps O(√N) steps of residuals instead of N), adding `tracking_cost` (the
`tracking` verdict's final-speed term) and `peak_torque_cost`; `within_limits` is the
verdict a search selects by; `evaluate_fn` runs the exact law over a batch.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, Literal

import jax
import jax.numpy as jnp
from jax import Array

from jaxchair._validate import number, string
from jaxchair.control import Controller
from jaxchair.physics import Model
from jaxchair.sim import (
    TRACKING_ABS,
    TRACKING_REL,
    Metrics,
    Scenario,
    SimConfig,
    cast_floats,
    closed_loop,
    input_validity,
    metrics_finalize,
    void_invalid,
)

TUNE_VERDICTS = ("balanced", "tracking")
"""The verdicts a tuning can aim for (`TuneObjective.verdict`): SPEC's `balanced`, or
`tracking` (balanced, and holding the commanded speed at the end)."""


@dataclasses.dataclass(frozen=True)
class TuneObjective:
    """What a run costs: a sum of time averages (each term is 1 where a run sits at its scale).

    Arguments:
    - `tau_w_max`, `tau_p_max`: the motor limits (N·m); exceeding them is penalised and a
      run that exceeds them does not count as balanced within limits.
    - `theta_b_scale`: pitch that costs 1 (rad): `w_theta_b · mean((θ_b / scale)²)`.
    - `speed_scale`: wheel-speed error that costs 1 (rad/s).
    - `power_scale`: power that costs 1 (W): `w_energy · mean((P_w² + P_p²) / scale²)`.
    - `w_theta_b`, `w_speed`, `w_energy`: weights of tracking and energy.
    - `w_torque`: weight of `mean(log1p(relu(|τ| / τ_max − 1)²))` over both motors: quadratic
      just past a limit, logarithmic far past it (a run that throws thousands of N·m before
      it falls should cost like a failure, not swamp the batch).
    - `w_peak_torque`: weight of the peak-torque term (`peak_torque_cost`), added once per
      run: the limits judge the peak, which the time average above barely sees.
    - `w_fall`: weight of the smooth fall penalty `(|θ_b| / θ_fall)⁴` while upright and 1
      after a fall, so a run that falls later costs less and a tilt heading for the ground
      costs more before it gets there.
    - `w_pendulum`: weight of the pendulum barrier `min((|θ_p| / θ_p_max)⁴, 1)` (PM only),
      held at 1 from the first time the pendulum leaves its range: SPEC counts such a run
      as not balanced. The default makes an overrun cost what a fall costs, so the tuner
      cannot buy fewer falls with more overruns (or the reverse) and call it progress.
    - `w_terminal`: weight of `log1p((θ_b(T) / 0.02)² + (θ̇_b(T) / 0.05)²)`: SPEC's
      `balanced` test at the horizon, softened.
    - `theta_p_max`: the pendulum range (rad) used by `w_pendulum`.
    - `verdict`: the verdict the tuning aims for and selects by, `"balanced"` (SPEC's) or
      `"tracking"` (balanced, and at the end |θ̇_w − ω_d| ≤ 0.1 |ω_d| + 0.5 rad/s). A run
      counts only if it also stays within the motor limits (`within_limits`).
    - `w_tracking`: weight of `log1p((e(T) / band)²)`, the final speed error e(T) = θ̇_w(T) −
      ω_d over the tracking band `0.1 |ω_d| + 0.5`: `tracking`'s test at the horizon,
      softened (0.69 w at the band's edge). Only when `verdict` is `"tracking"`; a balanced
      verdict's cost has no such term (its time-averaged `w_speed` term stays in both).
    """

    tau_w_max: float = 150.0
    tau_p_max: float = 50.0
    theta_b_scale: float = 0.1
    speed_scale: float = 10.0
    power_scale: float = 1000.0
    w_theta_b: float = 1.0
    w_speed: float = 0.1
    w_energy: float = 0.01
    w_torque: float = 50.0
    w_peak_torque: float = 30.0
    w_fall: float = 10.0
    w_pendulum: float = 250.0
    w_terminal: float = 1.0
    theta_p_max: float = math.pi / 2
    verdict: Literal["balanced", "tracking"] = "balanced"
    w_tracking: float = 5.0

    def __post_init__(self) -> None:
        string("TuneObjective.verdict", self.verdict, TUNE_VERDICTS)
        for f in dataclasses.fields(self):
            if f.name == "verdict":
                continue
            # Limits and scales divide: > 0; weights may be 0 (a term switched off).
            rule = {"positive": True} if f.name.endswith(("_max", "_scale")) else {"low": 0.0}
            value = number(f"TuneObjective.{f.name}", getattr(self, f.name), **rule)
            object.__setattr__(self, f.name, value)


def running_cost(
    record: dict,
    omega_d: Array,
    objective: TuneObjective,
    config: SimConfig,
    overrun: Array | bool = False,
) -> Array:
    """The integrand of `scenario_cost` at one sample instant (`record` from `closed_loop`;
    `overrun`: the pendulum has already left its range in this run)."""
    q, dq, tau, power = record["q"], record["dq"], record["tau"], record["power"]
    alive = record["alive"]
    o = objective
    theta_b, speed_error = q[0], dq[1] - omega_d
    limits = jnp.asarray([o.tau_w_max, o.tau_p_max][: tau.shape[0]], tau.dtype)
    excess = jax.nn.relu(jnp.abs(tau) / limits - 1.0)
    live = (
        o.w_theta_b * (theta_b / o.theta_b_scale) ** 2
        + o.w_speed * (speed_error / o.speed_scale) ** 2
        + o.w_energy * jnp.sum((power / o.power_scale) ** 2)
        + o.w_torque * jnp.sum(jnp.log1p(excess**2))
        + o.w_fall * (jnp.abs(theta_b) / config.theta_fall) ** 4
    )
    if q.shape[0] == 3:
        # Like a fall: a smooth barrier inside the range, its full value once the pendulum
        # has left it (SPEC: such a run is not balanced, whatever it does afterwards).
        barrier = jnp.minimum((q[2] / o.theta_p_max) ** 4, 1.0)
        live = live + o.w_pendulum * jnp.where(overrun, 1.0, barrier)
    # After a fall the state is frozen (closed_loop): what remains costs what a fall costs,
    # the tracking and pendulum terms at the frozen state included.
    fallen = o.w_fall + o.w_theta_b * (config.theta_fall / o.theta_b_scale) ** 2
    return jnp.where(alive, live, fallen)


def _segment_length(n_steps: int, checkpoint_every: int | None) -> int:
    """Steps per checkpointed segment: a divisor of `n_steps` near √n (or the one asked)."""
    if checkpoint_every is not None:
        if checkpoint_every < 1 or n_steps % checkpoint_every:
            raise ValueError(
                f"checkpoint_every: {checkpoint_every!r} must be a positive divisor of the "
                f"{n_steps} steps of the horizon"
            )
        return checkpoint_every
    target = max(1, round(math.sqrt(n_steps)))
    divisors = [d for d in range(1, n_steps + 1) if n_steps % d == 0]
    return min(divisors, key=lambda d: (abs(d - target), d))


def scenario_cost(
    model: Model,
    controller: Controller,
    scenario: Scenario,
    gains: Any,
    objective: TuneObjective = TuneObjective(),
    config: SimConfig = SimConfig(),
    checkpoint_every: int | None = None,
    check_inputs: bool = True,
) -> tuple[Array, Metrics]:
    """One run's cost under `objective` and its SPEC metrics (pure, differentiable in `gains`).

    Arguments:
    - `model`, `controller`, `scenario`, `gains`, `config`: as in `simulate`.
    - `objective`: the cost's weights and limits.
    - `checkpoint_every`: steps per `jax.checkpoint` segment (default ≈ √N): reverse mode
      stores one carry per segment and recomputes a segment's steps while going back.
    - `check_inputs`: judge the inputs here (below); False leaves that to the caller
      (`batch_validity`), and `invalid_input` false.

    Returns `(cost, metrics)`; differentiate with `has_aux=True`. Where the inputs (traced
    under `jit` / `vmap`, so not refused up front) are not a physical chair
    (`input_validity`), the cost is NaN and the metrics say `invalid_input`: every search
    drops such a scenario as it drops a non-finite one, and it counts as a failure.
    """
    gains = cast_floats(gains, scenario.initial.q.dtype)
    sim = closed_loop(model, controller, config)
    omega_d = scenario.reference.omega_d
    seg = _segment_length(config.n_steps, checkpoint_every)

    def one_step(c, _):
        carry, total = c
        overrun = carry.metrics.max_abs_theta_p > config.theta_p_max
        carry, rec = sim.step(carry, scenario, gains)
        return (carry, total + running_cost(rec, omega_d, objective, config, overrun)), None

    @jax.checkpoint
    def segment(c):
        return jax.lax.scan(one_step, c, None, length=seg)[0]

    def outer(c, _):
        return segment(c), None

    zero = jnp.zeros((), scenario.initial.q.dtype)
    (carry, total), _ = jax.lax.scan(
        outer, (sim.init(scenario, gains), zero), None, length=config.n_steps // seg
    )
    final = carry.state
    terminal = jnp.log1p(
        (final.q[0] / config.balance_theta_b) ** 2 + (final.dq[0] / config.balance_dtheta_b) ** 2
    )
    raw = metrics_finalize(carry.metrics, final, omega_d, config)
    cost = total / config.n_steps + objective.w_terminal * terminal
    if objective.verdict == "tracking":  # a Python branch: balanced's graph is unchanged
        cost = cost + tracking_cost(final.dq[1] - omega_d, omega_d, objective)
    cost = cost + peak_torque_cost(raw, objective)
    if not check_inputs:
        return cost, raw
    # A run whose traced inputs are not a physical chair earns nothing: its cost is NaN, so a
    # batch drops it (counted, no gradient, the worst finite cost in the risk) and it is
    # never balanced (its metrics are voided, as `simulate`'s are).
    invalid = ~input_validity(controller, scenario, gains, config)
    return jnp.where(invalid, jnp.nan, cost), void_invalid(raw, invalid)


def batch_validity(controller: Controller, config: SimConfig = SimConfig()) -> Callable:
    """`(gains, scenarios) -> valid (n,)`: `input_validity` of each scenario of a batch with
    `gains` (not jitted). The searches judge inputs in this program of its own and cost the
    runs with `check_inputs=False`: in one program with the run, the check changes how XLA
    compiles the cost, and a valid run's cost by a rounding.

    Arguments:
    - `controller`: its gains' rules; `config`: the step `dt` (the pushes' rule).
    """

    def one(gains: Any, scenario: Scenario) -> Array:
        gains = cast_floats(gains, scenario.initial.q.dtype)
        return input_validity(controller, scenario, gains, config)

    return jax.vmap(one, in_axes=(None, 0))


def tracking_cost(speed_error: Array, omega_d: Array, objective: TuneObjective) -> Array:
    """`w_tracking · log1p((e / band)²)`, `band = 0.1 |ω_d| + 0.5` rad/s: SPEC's tracking test
    on the final speed error `e`, softened (0 on the commanded speed, 0.69 w at the band's
    edge, logarithmic for a runaway, so one racing chair does not swamp the batch).

    Arguments:
    - `speed_error`: θ̇_w(T) − ω_d (rad/s).
    - `omega_d`: the commanded wheel speed (rad/s), which sets the band.
    - `objective`: its `w_tracking`.
    """
    band = TRACKING_REL * jnp.abs(omega_d) + TRACKING_ABS
    return objective.w_tracking * jnp.log1p((speed_error / band) ** 2)


def peak_torque_cost(metrics: Metrics, objective: TuneObjective) -> Array:
    """`w_peak_torque · Σ log1p((relu(peak|τ| / τ_max − 1) / 0.05)²)` over both motors.

    The limits are a verdict on the peak (a run counts as balanced within limits only if
    no sample exceeds them), and a time average cannot see a 1 ms spike at t = 0; this
    term can. 5 % over a limit costs 0.69 w, twice the limit 6 w. Zero for a run that fell.
    """
    o = objective
    cost = jnp.log1p((jax.nn.relu(metrics.peak_abs_tau_w / o.tau_w_max - 1.0) / 0.05) ** 2)
    # CM runs have no pendulum motor (peak 0); NaN would mean no sample at all.
    over_p = jax.nn.relu(jnp.nan_to_num(metrics.peak_abs_tau_p) / o.tau_p_max - 1.0)
    # Only for runs that stay up: a fall already costs what a failure costs, and the torque
    # thrown while falling says nothing about the gains' torque demand when they work.
    return jnp.where(metrics.fell, 0.0, o.w_peak_torque * (cost + jnp.log1p((over_p / 0.05) ** 2)))


def within_torque_limits(metrics: Metrics, objective: TuneObjective) -> Array:
    """The motors never past `objective`'s limits (its own, which may differ from a clip).

    Arguments:
    - `metrics`: one run's or a batch's `Metrics` (peaks of the applied torques).
    - `objective`: its `tau_w_max` and `tau_p_max`.
    """
    ok = metrics.peak_abs_tau_w <= objective.tau_w_max
    return ok & ~(metrics.peak_abs_tau_p > objective.tau_p_max)  # NaN (CM) passes


def within_limits(metrics: Metrics, objective: TuneObjective) -> Array:
    """The target verdict (SPEC's `balanced` or `tracking`, `objective.verdict`), and the
    motors never past `objective`'s limits.

    Arguments:
    - `metrics`: one run's or a batch's `Metrics`.
    - `objective`: its `verdict` and limits.
    """
    return getattr(metrics, objective.verdict) & within_torque_limits(metrics, objective)


def evaluate_fn(
    model: Model,
    controller: Controller,
    objective: TuneObjective = TuneObjective(),
    config: SimConfig = SimConfig(),
    check_inputs: bool = True,
) -> Callable[[Any, Scenario], tuple[Array, Metrics, Array]]:
    """`(gains, scenarios) -> (costs, metrics, within_limits)` over a batch (not jitted);
    `check_inputs` as in `scenario_cost`."""

    def one(gains: Any, scenario: Scenario):
        cost, metrics = scenario_cost(
            model, controller, scenario, gains, objective, config, check_inputs=check_inputs
        )
        return cost, metrics, within_limits(metrics, objective)

    return jax.vmap(one, in_axes=(None, 0))
