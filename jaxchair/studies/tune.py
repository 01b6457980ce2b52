"""Gain refinement by gradient descent through the simulator (and a gradient-free baseline).

The pieces are pure functions, composed by `tune`:

- `TuneObjective`: what a run costs (tracking, energy, torque limits, falls, pendulum range),
  per unit time so the weights compare; `mean_risk`, `cvar_risk`, `softmax_risk` aggregate
  the per-scenario costs of a batch into one number.
- `ScenarioBox`: the distribution scenarios are drawn from (θ_b0, Δm_b, ω_d, plant
  parameters), sampled with explicit `jax.random` keys.
- `scenario_cost`: one run's cost, as a `lax.scan` of checkpointed segments of the closed
  loop, so a 20 s, 1 kHz gradient keeps O(√N) steps of residuals instead of N.
- `batch_value_and_grad`: per-scenario values and gradients (vmapped), so a scenario whose
  gradient is not finite is dropped and counted rather than turning the batch's into NaN.
- `tune` (optax, Adam by default) and `cmaes_search` (pycma), on the same objective and the
  same budget of simulated scenario-steps; each hands its `SearchState` to `on_checkpoint`
  after every step and goes on from one (`resume=`) to the uninterrupted result.
- `TuneObjective.verdict`: the verdict aimed for and selected by, SPEC's `balanced` or
  `tracking` (which adds a final-speed term, `tracking_cost`).

Gains are optimised in log space (`log_gains` / `gains_from_log`): they stay positive and a
step changes each by a relative amount whatever its scale. A controller whose law is not
differentiable (HSMC's sign) is trained through a smooth stand-in that the caller names
(`train_controller`); validation and every reported number use the exact law.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxchair._validate import MAX_INT, MAX_SEED, integer, number, string
from jaxchair.control import Controller
from jaxchair.io._files import gains_to_dict
from jaxchair.physics._model import Model
from jaxchair.physics._params import PARAM_NAMES, TABLE_2, PhysicalParams
from jaxchair.sim._config import SimConfig
from jaxchair.sim._loop import Scenario, cast_floats, closed_loop, make_scenario
from jaxchair.sim._metrics import TRACKING_ABS, TRACKING_REL, Metrics, metrics_finalize
from jaxchair.sim._realism import (
    ACTUATOR_NAMES,
    NOISE_NAMES,
    PUSH_NAMES,
    REALISM_FIELDS,
    check_realism,
    realism_objects,
    sensing_key,
)

# --------------------------------------------------------------------------------------
# Risk measures: per-scenario costs (n,) -> one number. Pure, differentiable.


def mean_risk() -> Callable[[Array], Array]:
    """The expected cost: the batch mean."""

    def mean(costs: Array) -> Array:
        return jnp.mean(costs)

    mean.__name__ = "mean"
    return mean


def cvar_risk(alpha: float = 0.8) -> Callable[[Array], Array]:
    """CVaR_α: the mean of the worst (1 − α) fraction of the batch (at least one scenario)."""
    if not 0.0 <= alpha < 1.0:
        raise ValueError(f"cvar_risk: alpha must be in [0, 1), got {alpha!r}")

    def cvar(costs: Array) -> Array:
        k = max(1, math.ceil((1.0 - alpha) * costs.shape[0]))
        return jnp.mean(jax.lax.top_k(costs, k)[0])

    cvar.__name__ = f"cvar{alpha:g}"
    return cvar


def softmax_risk(temperature: float = 1.0) -> Callable[[Array], Array]:
    """A smooth worst case: `temperature · log mean exp(cost / temperature)` (→ max as T → 0)."""
    if not temperature > 0:
        raise ValueError(f"softmax_risk: temperature must be > 0, got {temperature!r}")

    def softmax(costs: Array) -> Array:
        n = costs.shape[0]
        return temperature * (jax.nn.logsumexp(costs / temperature) - jnp.log(n))

    softmax.__name__ = f"softmax{temperature:g}"
    return softmax


NOISE_INDEX = "noise_index"
"""The input column `sample_box` adds when its box has noise: each scenario's key index."""

RISKS: dict[str, Callable[..., Callable[[Array], Array]]] = {
    "mean": mean_risk,
    "cvar": cvar_risk,
    "softmax": softmax_risk,
}


# --------------------------------------------------------------------------------------
# The objective.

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
) -> tuple[Array, Metrics]:
    """One run's cost under `objective` and its SPEC metrics (pure, differentiable in `gains`).

    Arguments:
    - `model`, `controller`, `scenario`, `gains`, `config`: as in `simulate`.
    - `objective`: the cost's weights and limits.
    - `checkpoint_every`: steps per `jax.checkpoint` segment (default ≈ √N): reverse mode
      stores one carry per segment and recomputes a segment's steps while going back.

    Returns `(cost, metrics)`; differentiate with `has_aux=True`.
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
    metrics = metrics_finalize(carry.metrics, final, omega_d, config)
    cost = total / config.n_steps + objective.w_terminal * terminal
    if objective.verdict == "tracking":  # a Python branch: balanced's graph is unchanged
        cost = cost + tracking_cost(final.dq[1] - omega_d, omega_d, objective)
    return cost + peak_torque_cost(metrics, objective), metrics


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


# --------------------------------------------------------------------------------------
# Scenario distributions.


@dataclasses.dataclass(frozen=True)
class ScenarioBox:
    """A box of scenarios, each input uniform on its `(low, high)` (or fixed at a number).

    Arguments:
    - `theta_b0`: initial pitch (rad).
    - `delta_m_b`: body-mass uncertainty (kg).
    - `omega_d`: desired wheel speed (rad/s).
    - `params`: further plant-only physical parameters, name -> `(low, high)` or number,
      e.g. `{"l": (0.25, 0.35)}` (rider height); the controller keeps its nominal model.
    - `realism`: fixed realism magnitudes by their sweep names (`tau_w_max`, `tau_p_max`:
      real torque saturation; `motor_lag`; `noise_theta_b` … `noise_dtheta_p`: measurement
      noise, drawn afresh for every scenario of every batch), e.g.
      `{"tau_w_max": 150.0, "noise_theta_b": 0.002}`; empty: the paper's ideal chair. The
      push's (`push_force`, `push_start`, `push_duration`: one pulse) may also be
      `(low, high)` ranges, drawn per scenario like the inputs above.
    """

    theta_b0: tuple[float, float] | float = (-0.6, 0.6)
    delta_m_b: tuple[float, float] | float = (-30.0, 40.0)
    omega_d: tuple[float, float] | float = 10.0
    params: dict[str, tuple[float, float] | float] = dataclasses.field(default_factory=dict)
    realism: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def has_push(self) -> bool:
        return "push_force" in self.realism

    @property
    def fixed_realism(self) -> dict[str, float]:
        """The realism magnitudes that are numbers (the push's ranges are `ranges()`'s)."""
        return {k: v for k, v in self.realism.items() if not isinstance(v, (tuple, list))}

    @property
    def central_realism(self) -> dict[str, float]:
        """The realism magnitudes with each range at its midpoint (held-out maps, checks)."""
        ranges = self.ranges()
        return {k: 0.5 * sum(ranges[k]) if k in ranges else v for k, v in self.realism.items()}

    @property
    def has_actuators(self) -> bool:
        return any(k in ACTUATOR_NAMES for k in self.realism)

    @property
    def has_noise(self) -> bool:
        return any(k in NOISE_NAMES for k in self.realism)

    def __post_init__(self) -> None:
        unknown_realism = sorted(set(self.realism) - set(REALISM_FIELDS))
        if unknown_realism:
            raise ValueError(
                f"ScenarioBox.realism: unknown option(s) {unknown_realism}; known: "
                f"{list(REALISM_FIELDS)}"
            )
        ranged = sorted(set(self.realism) - set(self.fixed_realism))
        if set(ranged) - set(PUSH_NAMES):
            raise ValueError(
                f"ScenarioBox.realism: only the push may take a (low, high) range, not "
                f"{sorted(set(ranged) - set(PUSH_NAMES))}"
            )
        check_realism(self.fixed_realism)
        unknown = sorted(set(self.params) - set(PARAM_NAMES))
        if unknown:
            raise ValueError(
                f"ScenarioBox.params: unknown parameter(s) {unknown}; known: {list(PARAM_NAMES)}"
            )
        ranges = self.ranges()
        for name, value in ranges.items():
            lo, hi = value
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise ValueError(f"ScenarioBox.{name}: need finite low <= high, got {value!r}")
        for corner in (0, 1):  # a ranged push, at both ends
            check_realism({**self.fixed_realism, **{k: ranges[k][corner] for k in ranged}})
        # The plant at the box's corners must be physical, as `sweep` and `simulate` demand:
        # every parameter rule is a lower bound, so the low corner decides (m_b: its own low
        # value, or the nominal one, plus the lowest Δm_b).
        if "m_b" in self.params and ranges["delta_m_b"] != (0.0, 0.0):
            # As in a sweep: an absolute plant mass and a mass error are two names for one
            # quantity (set delta_m_b to 0 to give m_b itself).
            raise ValueError("ScenarioBox: give an m_b range or a delta_m_b range, not both")
        low = {k: ranges[k][0] for k in self.params}
        low["m_b"] = low.get("m_b", TABLE_2.m_b) + ranges["delta_m_b"][0]
        try:
            TABLE_2.replace(**low)
            TABLE_2.replace(**{k: ranges[k][1] for k in self.params})
        except ValueError as exc:
            raise ValueError(
                f"ScenarioBox: the plant at the box's corner is not physical: {exc}"
            ) from None

    def ranges(self) -> dict[str, tuple[float, float]]:
        """Every input as a `(low, high)` pair (a fixed value is `(v, v)`)."""

        def pair(name: str, v: Any) -> tuple[float, float]:
            if not isinstance(v, (tuple, list)):
                v = number(f"ScenarioBox.{name}", v)
                return v, v
            if len(v) != 2:
                raise ValueError(f"ScenarioBox.{name}: expected (low, high) or a number, got {v!r}")
            return number(f"ScenarioBox.{name} low", v[0]), number(f"ScenarioBox.{name} high", v[1])

        out = {"theta_b0": pair("theta_b0", self.theta_b0)}
        out["delta_m_b"] = pair("delta_m_b", self.delta_m_b)
        out["omega_d"] = pair("omega_d", self.omega_d)
        out.update({k: pair(k, v) for k, v in self.params.items()})
        out.update({k: pair(k, v) for k, v in self.realism.items() if k not in self.fixed_realism})
        return out


def sample_box(key: Array, box: ScenarioBox, n: int, dtype: Any = None) -> dict[str, Array]:
    """`n` scenarios' inputs drawn uniformly from `box` (one column per input)."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    ranges = box.ranges()
    keys = jax.random.split(key, len(ranges) + 1)
    columns = {
        name: jax.random.uniform(k, (n,), dtype, lo, hi)
        for k, (name, (lo, hi)) in zip(keys[1:], ranges.items(), strict=True)
    }
    if box.has_noise:  # each scenario's noise key: sensing_key(0, index), index drawn here
        columns[NOISE_INDEX] = jax.random.randint(keys[0], (n,), 0, jnp.iinfo(jnp.int32).max)
    return columns


def scenarios_from_inputs(
    model: Model,
    inputs: dict[str, Array],
    nominal: PhysicalParams = TABLE_2,
    dtype: Any = None,
    realism: dict[str, float] | None = None,
) -> Scenario:
    """A batch of scenarios (leading axis) from input columns (`sample_box`'s output), with
    the fixed realism magnitudes `realism` (a `ScenarioBox.realism`) on every scenario."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    has_push = "push_force" in (realism or {}) or "push_force" in inputs
    realism = {k: v for k, v in (realism or {}).items() if not isinstance(v, (tuple, list))}
    has_actuators = any(k in ACTUATOR_NAMES for k in realism)
    has_noise = any(k in NOISE_NAMES for k in realism)

    def one(values: dict[str, Array]) -> Scenario:
        plant = {k: v - getattr(nominal, k) for k, v in values.items() if k in PARAM_NAMES}
        key = sensing_key(0, values[NOISE_INDEX]) if has_noise else None
        magnitudes = {**realism, **{k: v for k, v in values.items() if k in PUSH_NAMES}}
        actuators, sensing, push = realism_objects(
            magnitudes, has_actuators, has_noise, key, push=has_push
        )
        return make_scenario(
            model,
            theta_b0=values["theta_b0"],
            omega_d=values["omega_d"],
            delta_m_b=values["delta_m_b"],
            nominal=nominal,
            plant_deltas=plant,
            dtype=dtype,
            actuators=actuators,
            sensing=sensing,
            push=push,
        )

    return jax.vmap(one)(inputs)


# --------------------------------------------------------------------------------------
# Log-space gains.


def log_gains(controller: Controller, gains: Any, names: tuple[str, ...]) -> Array:
    """The optimiser's variables: log of the gains named in `names` (all must be > 0)."""
    values = gains_to_dict(gains)
    bad = [n for n in names if not values[n] > 0]
    if bad:
        raise ValueError(
            f"cannot tune gain(s) {bad} of {controller.name!r} from a value <= 0 (gains are "
            f"tuned in log space); start from positive values or leave them out of --tune"
        )
    return jnp.log(jnp.asarray([values[n] for n in names]))


def gains_from_log(
    controller: Controller, base: Any, names: tuple[str, ...], log_values: Array
) -> Any:
    """`base` with the gains in `names` replaced by `exp(log_values)` (traceable)."""
    values = {n: getattr(base, n) for n in controller.gain_names}
    values.update({n: jnp.exp(log_values[i]) for i, n in enumerate(names)})
    # Unflatten, not the constructor: under jit the values are tracers, and validation
    # already ran on `base`.
    treedef = jax.tree_util.tree_structure(base)
    return jax.tree_util.tree_unflatten(treedef, [values[f.name] for f in dataclasses.fields(base)])


# --------------------------------------------------------------------------------------
# Batched values and gradients.


class BatchValue(NamedTuple):
    """One batch's aggregated objective and what went into it."""

    value: Array  # the risk measure of the finite per-scenario costs
    grad: Array  # d value / d log-gains (zeros where nothing was finite)
    costs: Array  # per-scenario costs (NaN where not finite)
    n_dropped: Array  # scenarios whose cost or gradient was not finite


def batch_value_and_grad(
    cost_fn: Callable[[Array, Scenario], Array],
    risk: Callable[[Array], Array],
    scenario_clip: float | None = None,
) -> Callable[[Array, Scenario], BatchValue]:
    """Aggregate per-scenario costs and gradients, dropping any that are not finite.

    Arguments:
    - `cost_fn(log_gains, scenario) -> cost`: one scenario's cost.
    - `risk`: per-scenario costs -> one number (`mean_risk()`, `cvar_risk()`, ...).
    - `scenario_clip`: if set, each scenario's gradient is scaled down to at most this
      many times the batch's median gradient norm before aggregation. Gradients through
      a long rollout of a chaotic run (a spinning pendulum) can be orders of magnitude
      larger than the rest and point anywhere; this keeps one of them from steering the
      step. `None`: the exact gradient of `risk`.

    The gradient of `risk` is assembled as Σ_i ∂risk/∂J_i ∇J_i from per-scenario
    gradients (vmapped), so one scenario's NaN never reaches the others' sum.
    """
    per_scenario = jax.vmap(jax.value_and_grad(cost_fn), in_axes=(None, 0))

    def run(log_values: Array, scenarios: Scenario) -> BatchValue:
        costs, grads = per_scenario(log_values, scenarios)
        finite = jnp.isfinite(costs) & jnp.all(jnp.isfinite(grads), axis=-1)
        n_finite = jnp.sum(finite)
        # Dropped scenarios get the worst finite cost (so a CVaR still sees a bad batch) and
        # no gradient.
        worst = jnp.max(jnp.where(finite, costs, -jnp.inf))
        filled = jnp.where(finite, costs, jnp.where(n_finite > 0, worst, 0.0))
        value, weights = jax.value_and_grad(risk)(filled)
        weights = jnp.where(finite, weights, 0.0)
        grads = jnp.where(finite[:, None], grads, 0.0)
        if scenario_clip is not None:
            norms = jnp.linalg.norm(grads, axis=-1)
            median = jnp.nanmedian(jnp.where(finite, norms, jnp.nan))
            limit = jnp.where(n_finite > 0, scenario_clip * median, jnp.inf)  # none: no clip
            grads = grads * jnp.minimum(1.0, limit / jnp.maximum(norms, 1e-300))[:, None]
        grad = jnp.sum(weights[:, None] * grads, axis=0)
        return BatchValue(
            value=value,
            grad=grad,
            costs=jnp.where(finite, costs, jnp.nan),
            n_dropped=costs.shape[0] - n_finite,
        )

    return run


# --------------------------------------------------------------------------------------
# Evaluation with the exact law.


def evaluate_fn(
    model: Model,
    controller: Controller,
    objective: TuneObjective = TuneObjective(),
    config: SimConfig = SimConfig(),
) -> Callable[[Any, Scenario], tuple[Array, Metrics, Array]]:
    """`(gains, scenarios) -> (costs, metrics, within_limits)` over a batch (not jitted)."""

    def one(gains: Any, scenario: Scenario):
        cost, metrics = scenario_cost(model, controller, scenario, gains, objective, config)
        return cost, metrics, within_limits(metrics, objective)

    return jax.vmap(one, in_axes=(None, 0))


# --------------------------------------------------------------------------------------
# Optimisers.


def default_optimizer(learning_rate: float = 0.05, steps: int = 60, clip_norm: float = 1.0) -> Any:
    """Adam on log-gains after global-norm clipping, its rate cosine-decayed to 10 %."""
    import optax

    schedule = optax.cosine_decay_schedule(learning_rate, max(steps, 1), alpha=0.1)
    return optax.chain(optax.clip_by_global_norm(clip_norm), optax.adam(schedule))


@dataclasses.dataclass(frozen=True)
class TuneSettings:
    """How a search runs (both `tune` and `cmaes_search`).

    Arguments:
    - `steps`: optimiser steps (gradient) or generations (CMA-ES: derived from the budget).
    - `batch`: training scenarios per step, drawn afresh each step from the box.
    - `validation`: held-out validation scenarios (one fixed batch, exact law).
    - `eval_every`: validate every this many steps (and at the last).
    - `patience`: stop after this many validations without improvement (0: never).
    - `seed`: the root of every key (training batches, validation batch, CMA-ES).
    - `checkpoint_every`: steps per `jax.checkpoint` segment (default ≈ √N).
    - `scenario_clip`: per-scenario gradient clipping at this multiple of the batch's
      median norm (see `batch_value_and_grad`); `None` for the plain gradient.
    """

    steps: int = 60
    batch: int = 64
    validation: int = 256
    eval_every: int = 5
    patience: int = 0
    seed: int = 0
    checkpoint_every: int | None = None
    scenario_clip: float | None = 3.0

    def __post_init__(self) -> None:
        if self.scenario_clip is not None:
            clip = number("TuneSettings.scenario_clip", self.scenario_clip, positive=True)
            object.__setattr__(self, "scenario_clip", clip)
        for name, low in (("steps", 1), ("batch", 1), ("validation", 1), ("eval_every", 1)):
            object.__setattr__(
                self, name, integer(f"TuneSettings.{name}", getattr(self, name), low=low)
            )
        for name, high in (("patience", MAX_INT), ("seed", MAX_SEED)):
            value = integer(f"TuneSettings.{name}", getattr(self, name), high=high)
            object.__setattr__(self, name, value)
        if self.checkpoint_every is not None:
            every = integer("TuneSettings.checkpoint_every", self.checkpoint_every, low=1)
            object.__setattr__(self, "checkpoint_every", every)


class TuneResult(NamedTuple):
    """What a search found and how it got there.

    - `gains`: the best gains by validation (the target verdict's within-limits fraction,
      `selection_key`, then objective), as the controller's gains pytree.
    - `best`: the history record of those gains.
    - `history`: one dict per step (objective, gains; validation numbers where evaluated).
    - `scenario_steps`: simulated training scenario-steps (the budget; validation excluded).
    - `seconds`: wall time, compilation included.
    """

    gains: Any
    best: dict
    history: list[dict]
    scenario_steps: int
    seconds: float


def _batch_sharding(n: int) -> Any:
    """Split a batch of `n` scenarios over the local devices (CPU cores as host devices),
    or `None` where it does not divide evenly or there is one device."""
    devices = jax.local_devices()
    if len(devices) < 2 or n % len(devices):
        return None
    mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))


def _batch_sampler(
    model: Model, box: ScenarioBox, n: int, nominal: PhysicalParams, dtype: Any
) -> Callable[[Array], Scenario]:
    """`key -> n scenarios from box`, jitted, laid out over the local devices: every
    computation on the batch is then split between them by jit's sharding propagation."""

    def draw(key: Array) -> Scenario:
        inputs = sample_box(key, box, n, dtype)
        return scenarios_from_inputs(model, inputs, nominal, dtype, box.realism)

    return jax.jit(draw, out_shardings=_batch_sharding(n))


class _Validator:
    """The fixed validation batch and the exact-law evaluation, compiled once."""

    def __init__(self, model, controller, objective, config, box, settings, dtype, nominal):
        key = jax.random.fold_in(jax.random.PRNGKey(settings.seed), 1)
        draw = _batch_sampler(model, box, settings.validation, nominal, dtype)
        self.scenarios = draw(key)
        self.objective = objective
        self.run = jax.jit(evaluate_fn(model, controller, objective, config))

    def __call__(self, gains: Any, risk: Callable[[Array], Array]) -> dict[str, float]:
        costs, metrics, _ = self.run(gains, self.scenarios)
        finite = np.isfinite(np.asarray(costs))
        filled = np.where(finite, np.asarray(costs), np.nanmax(np.where(finite, costs, -np.inf)))
        torque_ok = np.asarray(within_torque_limits(metrics, self.objective))
        balanced, tracking = np.asarray(metrics.balanced), np.asarray(metrics.tracking)
        # Both verdicts whatever the target verdict: a report shows tracking beside balanced.
        return {
            "val_objective": float(risk(jnp.asarray(filled))),
            "val_balanced_within_limits": float(np.mean(balanced & torque_ok)),
            "val_tracking_within_limits": float(np.mean(tracking & torque_ok)),
            "val_balanced": float(np.mean(balanced)),
            "val_tracking": float(np.mean(tracking)),
            "val_fell": float(np.mean(np.asarray(metrics.fell))),
        }


def selection_key(objective: TuneObjective) -> str:
    """The validation number a search keeps its best gains by: the validated fraction of
    the target verdict within limits (`val_balanced_within_limits`, `val_tracking_...`).

    Arguments:
    - `objective`: its `verdict`.
    """
    return f"val_{objective.verdict}_within_limits"


def _better(record: dict, best: dict | None, key: str) -> bool:
    if best is None:
        return True
    return (record[key], -record["val_objective"]) > (best[key], -best["val_objective"])


def _progress(total: int, enabled: bool, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, disable=not enabled, desc=desc, unit="step", leave=False)


class _Search(NamedTuple):
    """What both searches share: the plant, the exact law, the gains to tune, the scenario
    box, the objective and the horizons, with every default filled in."""

    model: Model
    controller: Controller
    box: ScenarioBox
    objective: TuneObjective
    risk: Callable[[Array], Array]
    settings: TuneSettings
    gains: Any
    names: tuple[str, ...]
    config: SimConfig
    train_config: SimConfig
    nominal: PhysicalParams
    dtype: Any

    @classmethod
    def of(
        cls,
        model: Model,
        controller: Controller,
        box: ScenarioBox,
        objective: TuneObjective,
        risk: Callable[[Array], Array] | None,
        settings: TuneSettings,
        gains: Any,
        names: tuple[str, ...] | None,
        config: SimConfig,
        train_config: SimConfig | None,
        nominal: PhysicalParams,
        dtype: Any,
    ) -> _Search:
        """The searches' defaults: mean risk, the paper's gains, all of them, the
        validation horizon for training, JAX's default float."""
        risk = mean_risk() if risk is None else risk
        gains = controller.default_gains if gains is None else gains
        names = controller.gain_names if names is None else tuple(names)
        dtype = jnp.result_type(float) if dtype is None else dtype
        train_config = config if train_config is None else train_config
        fields = (model, controller, box, objective, risk, settings, gains, names, config)
        return cls(*fields, train_config, nominal, dtype)

    def validator(self) -> Callable[[Any], dict[str, float]]:
        """Validation of gains with the exact law on the fixed batch (compiled once)."""
        s = self
        validate = _Validator(
            s.model, s.controller, s.objective, s.config, s.box, s.settings, s.dtype, s.nominal
        )
        return lambda g: validate(g, s.risk)


class ResumeError(ValueError):
    """A `SearchState` this search cannot go on from (another search's, or damaged)."""


class SearchState(NamedTuple):
    """Where a search stands after some iterations: enough to continue it and get, bit for
    bit, what an uninterrupted search gets (`tune(..., resume=)`, `cmaes_search`'s too).

    - `history`: the records so far (`TuneResult.history`, one per iteration done).
    - `best`: the index in `history` of the best validated record (None before the first).
    - `stale`: validations since the best one (for `TuneSettings.patience`).
    - `arrays`: the search's own state, by name: the log-gains and the optimizer's state
      (`tune`), or every generation's candidates and their values (`cmaes_search`, which
      rebuilds its strategy by replaying them).
    """

    history: list[dict]
    best: int | None
    stale: int
    arrays: dict[str, np.ndarray]


class _Steps(NamedTuple):
    """A search's moves, for `_run_search`: how many, the scenario-steps each simulates,
    the log-gains now (`current()`), one move (`advance(i)`), validation, and its state as
    arrays (`snapshot()`) and back (`restore(arrays, moves_done)`)."""

    iterations: int
    steps_per_iteration: int
    current: Callable[[], Array]
    advance: Callable[[int], dict[str, Any]]
    validate: Callable[[Any], dict[str, float]]
    snapshot: Callable[[], dict[str, np.ndarray]]
    restore: Callable[[dict[str, np.ndarray], int], None]


def _check_resume(state: SearchState, iterations: int) -> None:
    """Refuse a `SearchState` that cannot be this search's (before restoring it)."""
    n = len(state.history)
    if not 1 <= n <= iterations + 1:
        raise ResumeError(f"{n} records, expected 1 to {iterations + 1}")
    if [r.get("step") for r in state.history] != list(range(n)):
        raise ResumeError("the history's steps are not 0, 1, 2, ...")
    if state.best is not None and not (0 <= state.best < n):
        raise ResumeError(f"best record {state.best} is not in the history")
    if not isinstance(state.stale, int) or state.stale < 0:
        raise ResumeError(f"stale must be a count, got {state.stale!r}")


def _run_search(
    s: _Search,
    steps: _Steps,
    *,
    bar: Any,
    on_record: Callable[[dict, dict | None], None] | None,
    started: float,
    resume: SearchState | None = None,
    on_checkpoint: Callable[[SearchState], None] | None = None,
) -> TuneResult:
    """The loop both searches share: validate on schedule, step, record, keep the best,
    stop early; `steps.current()` gives the log-gains now, `steps.advance(i)` takes step `i`.
    From `resume` it goes on where that state stopped; `on_checkpoint` gets the state after
    every iteration."""
    controller, settings, iterations = s.controller, s.settings, steps.iterations
    key = selection_key(s.objective)
    history: list[dict] = []
    best_index: int | None = None
    stale = 0
    if resume is not None:
        _check_resume(resume, iterations)
        history = [dict(r) for r in resume.history]
        best_index, stale = resume.best, resume.stale
        steps.restore(resume.arrays, min(len(history), iterations))
        started -= history[-1].get("seconds", 0.0)  # seconds keep counting from the stop
        bar.update(min(len(history), iterations))
    best = None if best_index is None else history[best_index]
    i = len(history)
    while i <= iterations and not (settings.patience and stale >= settings.patience):
        now = gains_from_log(controller, s.gains, s.names, steps.current())
        record: dict[str, Any] = {"step": i, "gains": gains_to_dict(now)}
        evaluate = i % settings.eval_every == 0 or i == iterations
        if evaluate:
            record.update(steps.validate(now))
        if i < iterations:
            record.update(steps.advance(i))
        record["scenario_steps"] = min(i + 1, iterations) * steps.steps_per_iteration
        record["seconds"] = time.perf_counter() - started
        history.append(record)
        if evaluate:
            if _better(record, best, key):
                best, best_index, stale = record, i, 0
            else:
                stale += 1
        if on_record is not None:
            on_record(record, best)
        if on_checkpoint is not None:
            on_checkpoint(SearchState(list(history), best_index, stale, steps.snapshot()))
        bar.update(1 if i < iterations else 0)
        bar.set_postfix(obj=f"{record.get('objective', float('nan')):.3g}", val=f"{best[key]:.2f}")
        i += 1
    bar.close()
    assert best is not None
    return TuneResult(
        gains=controller.make_gains(**best["gains"]),
        best=best,
        history=history,
        scenario_steps=history[-1]["scenario_steps"],
        seconds=time.perf_counter() - started,
    )


def tune(
    model: Model,
    controller: Controller,
    *,
    box: ScenarioBox = ScenarioBox(),
    objective: TuneObjective = TuneObjective(),
    risk: Callable[[Array], Array] | None = None,
    settings: TuneSettings = TuneSettings(),
    optimizer: Any = None,
    gains: Any = None,
    names: tuple[str, ...] | None = None,
    train_controller: Controller | None = None,
    config: SimConfig = SimConfig(),
    train_config: SimConfig | None = None,
    nominal: PhysicalParams = TABLE_2,
    dtype: Any = None,
    progress: bool = False,
    on_record: Callable[[dict, dict | None], None] | None = None,
    resume: SearchState | None = None,
    on_checkpoint: Callable[[SearchState], None] | None = None,
) -> TuneResult:
    """Refine `controller`'s gains by gradient descent through the simulator.

    Arguments:
    - `model`, `controller`: the plant and the exact law every validation uses.
    - `box`: the scenario distribution; each step draws `settings.batch` fresh scenarios.
    - `objective`, `risk`: the per-scenario cost and its aggregate (default `mean_risk()`).
    - `settings`: steps, batch sizes, validation cadence, early stopping, seed.
    - `optimizer`: an optax `GradientTransformation` on log-gains (default
      `default_optimizer(steps=settings.steps)`: clipped Adam, cosine schedule).
    - `gains`: the starting gains (default the paper's); `names`: those to tune (default all).
    - `train_controller`: the law differentiated (default `controller`); for HSMC pass
      `hsmc(switching=smooth_sign(w))`. It must take the same gains.
    - `config`: horizon and step of validation (and of training unless `train_config`).
    - `train_config`: a cheaper training horizon, e.g. `SimConfig(T=10)`; validation keeps
      `config`, so what is reported is never judged on the shorter horizon.
    - `nominal`, `dtype`: the controller's model parameters, float type.
    - `progress`: a tqdm bar on stderr.
    - `on_record(record, best)`: called after each step (e.g. to save the history).
    - `on_checkpoint(state)`: called after each step with the `SearchState` (log-gains,
      optimizer state, history) that `resume=` continues from: a search resumed with the
      same arguments gives the gains and history (but `seconds`) of one never interrupted.
    """
    started = time.perf_counter()
    s = _Search.of(
        model,
        controller,
        box,
        objective,
        risk,
        settings,
        gains,
        names,
        config,
        train_config,
        nominal,
        dtype,
    )
    train_controller = controller if train_controller is None else train_controller
    if train_controller.gains_type is not controller.gains_type:
        raise ValueError("train_controller must take the same gains type as controller")
    optimizer = default_optimizer(steps=settings.steps) if optimizer is None else optimizer
    steps = _gradient_steps(s, train_controller, optimizer)
    bar = _progress(settings.steps, progress, f"tune {controller.name}")
    return _run_search(
        s,
        steps,
        bar=bar,
        on_record=on_record,
        started=started,
        resume=resume,
        on_checkpoint=on_checkpoint,
    )


def _gradient_steps(s: _Search, train_controller: Controller, optimizer: Any) -> _Steps:
    """`tune`'s moves: one optimizer step on the batch gradient of the law trained through,
    on fresh scenarios each step."""

    def cost(log_values: Array, scenario: Scenario):
        g = gains_from_log(s.controller, s.gains, s.names, log_values)
        c, _ = scenario_cost(
            s.model,
            train_controller,
            scenario,
            g,
            s.objective,
            s.train_config,
            s.settings.checkpoint_every,
        )
        return c

    value_and_grad = jax.jit(batch_value_and_grad(cost, s.risk, s.settings.scenario_clip))

    draw = _batch_sampler(s.model, s.box, s.settings.batch, s.nominal, s.dtype)

    validate = s.validator()
    state = {"params": log_gains(s.controller, s.gains, s.names).astype(s.dtype)}
    state["opt"] = optimizer.init(state["params"])
    train_key = jax.random.fold_in(jax.random.PRNGKey(s.settings.seed), 0)

    def advance(step: int) -> dict[str, Any]:
        out = value_and_grad(state["params"], draw(jax.random.fold_in(train_key, step)))
        updates, state["opt"] = optimizer.update(out.grad, state["opt"], state["params"])
        state["params"] = state["params"] + updates
        return {
            "objective": float(out.value),
            "dropped": int(out.n_dropped),
            "grad_norm": float(jnp.linalg.norm(out.grad)),
        }

    def snapshot() -> dict[str, np.ndarray]:
        leaves = jax.tree_util.tree_leaves(state["opt"])
        return {"params": np.asarray(state["params"])} | {
            f"opt_{k:03d}": np.asarray(leaf) for k, leaf in enumerate(leaves)
        }

    def restore(arrays: dict[str, np.ndarray], done: int) -> None:
        leaves, treedef = jax.tree_util.tree_flatten(state["opt"])
        names = ["params", *(f"opt_{k:03d}" for k in range(len(leaves)))]
        if sorted(arrays) != sorted(names):
            raise ResumeError("the stored optimizer state is not this optimizer's")
        for name, like in zip(names, [state["params"], *leaves], strict=True):
            a = arrays[name]
            if a.shape != like.shape or a.dtype != like.dtype:
                raise ResumeError(f"the stored {name} is {a.dtype}{list(a.shape)}")
        state["params"] = jnp.asarray(arrays["params"])
        stored = [jnp.asarray(arrays[n]) for n in names[1:]]
        state["opt"] = jax.tree_util.tree_unflatten(treedef, stored)

    steps_per_iteration = s.settings.batch * s.train_config.n_steps
    return _Steps(
        s.settings.steps,
        steps_per_iteration,
        lambda: state["params"],
        advance,
        validate,
        snapshot,
        restore,
    )


def cmaes_search(
    model: Model,
    controller: Controller,
    *,
    budget: int,
    box: ScenarioBox = ScenarioBox(),
    objective: TuneObjective = TuneObjective(),
    risk: Callable[[Array], Array] | None = None,
    settings: TuneSettings = TuneSettings(),
    popsize: int | None = None,
    per_candidate: int | None = None,
    sigma0: float = 0.5,
    gains: Any = None,
    names: tuple[str, ...] | None = None,
    config: SimConfig = SimConfig(),
    train_config: SimConfig | None = None,
    nominal: PhysicalParams = TABLE_2,
    dtype: Any = None,
    progress: bool = False,
    on_record: Callable[[dict, dict | None], None] | None = None,
    resume: SearchState | None = None,
    on_checkpoint: Callable[[SearchState], None] | None = None,
) -> TuneResult:
    """The gradient-free baseline: CMA-ES (pycma) on log-gains, same objective and budget.

    Each generation evaluates `popsize` candidates with the exact law on one fresh batch of
    `per_candidate` scenarios (common random numbers; default 8: with fewer, the ranking of
    candidates over this box is mostly noise), and runs as many whole generations as
    `budget` allows, never more. Validation, selection and
    history are `tune`'s.

    Arguments:
    - `budget`: simulated training scenario-steps (e.g. a `tune` run's `scenario_steps`).
    - `popsize`: candidates per generation (default pycma's 4 + 3 ln n).
    - `per_candidate`: scenarios each candidate is judged on per generation.
    - `sigma0`: initial step size in log-gain units (0.5: about ×1.6).
    - The rest as in `tune` (`settings.steps` is not used; the budget decides). A resumed
      search rebuilds the strategy by replaying its stored generations (`ask`, then `tell`
      the stored values), checking that each `ask` gives the stored candidates bit for bit.
    """
    started = time.perf_counter()
    s = _Search.of(
        model,
        controller,
        box,
        objective,
        risk,
        settings,
        gains,
        names,
        config,
        train_config,
        nominal,
        dtype,
    )
    steps = _cmaes_steps(s, budget, popsize, 8 if per_candidate is None else per_candidate, sigma0)
    bar = _progress(steps.iterations, progress, f"cma-es {controller.name}")
    return _run_search(
        s,
        steps,
        bar=bar,
        on_record=on_record,
        started=started,
        resume=resume,
        on_checkpoint=on_checkpoint,
    )


def _cmaes_steps(
    s: _Search, budget: int, popsize: int | None, per_candidate: int, sigma0: float
) -> _Steps:
    """`cmaes_search`'s moves: whole generations of candidates, each judged with the exact
    law on one fresh batch, as many as the budget allows (at least one)."""
    import cma

    x0 = np.asarray(log_gains(s.controller, s.gains, s.names), dtype=np.float64)
    options = {"seed": s.settings.seed + 1, "verbose": -9}
    if popsize is not None:
        options["popsize"] = popsize
    es = cma.CMAEvolutionStrategy(x0, sigma0, options)
    lam = es.popsize
    steps_per_generation = lam * per_candidate * s.train_config.n_steps
    generations = budget // steps_per_generation
    if generations < 1:
        raise ValueError(
            f"cmaes_search: a budget of {budget} scenario-steps is less than one generation "
            f"({lam} candidates × {per_candidate} scenarios × {s.train_config.n_steps} steps)"
        )
    # Every generation's candidates and the values told: the state a resume replays (pycma
    # draws from NumPy's global generator, which its constructor seeds).
    told: dict[str, list] = {"candidates": [], "values": []}
    advance = _generation(s, es, per_candidate, told)

    def current() -> Array:
        return jnp.asarray(es.result.xfavorite if es.countiter else x0, s.dtype)

    def snapshot() -> dict[str, np.ndarray]:
        return {
            "candidates": np.asarray(told["candidates"], np.float64).reshape(-1, lam, x0.size),
            "values": np.asarray(told["values"], np.float64).reshape(-1, lam),
        }

    def restore(arrays: dict[str, np.ndarray], done: int) -> None:
        candidates, values = arrays.get("candidates"), arrays.get("values")
        if sorted(arrays) != ["candidates", "values"] or (
            candidates.shape != (done, lam, x0.size) or values.shape != (done, lam)
        ):
            raise ResumeError(f"the stored CMA-ES state is not {done} generations of {lam}")
        for g in range(done):
            asked = es.ask()
            if not np.array_equal(np.stack(asked), candidates[g]):
                raise ResumeError(
                    f"CMA-ES does not replay its stored generation {g} (another pycma or NumPy?)"
                )
            es.tell(asked, [float(v) for v in values[g]])
            told["candidates"].append(np.stack(asked))
            told["values"].append(np.asarray(values[g]))

    return _Steps(
        generations, steps_per_generation, current, advance, s.validator(), snapshot, restore
    )


def _generation(
    s: _Search, es: Any, per_candidate: int, told: dict[str, list]
) -> Callable[[int], dict[str, Any]]:
    """One CMA-ES generation: ask for candidates, cost each on the generation's fresh batch
    (a non-finite cost counts as the worst), tell the strategy their risks (and `told`)."""

    def candidate_costs(log_values: Array, scenarios: Scenario) -> Array:
        g = gains_from_log(s.controller, s.gains, s.names, log_values)
        return jax.vmap(
            lambda one: scenario_cost(
                s.model,
                s.controller,
                one,
                g,
                s.objective,
                s.train_config,
                s.settings.checkpoint_every,
            )[0]
        )(scenarios)

    population_costs = jax.jit(jax.vmap(candidate_costs, in_axes=(0, None)))

    draw = _batch_sampler(s.model, s.box, per_candidate, s.nominal, s.dtype)

    train_key = jax.random.fold_in(jax.random.PRNGKey(s.settings.seed), 2)

    def advance(generation: int) -> dict[str, Any]:
        candidates = es.ask()
        scenarios = draw(jax.random.fold_in(train_key, generation))
        costs = np.asarray(population_costs(jnp.asarray(np.stack(candidates), s.dtype), scenarios))
        finite = np.isfinite(costs)
        worst = np.max(costs[finite]) if finite.any() else 0.0
        values = [
            float(s.risk(jnp.asarray(np.where(f, c, worst))))
            for c, f in zip(costs, finite, strict=True)
        ]
        es.tell(candidates, values)
        told["candidates"].append(np.stack(candidates))
        told["values"].append(np.asarray(values, np.float64))
        return {"objective": float(np.min(values)), "dropped": int(np.sum(~finite))}

    return advance
