"""Beyond the paper's ideal chair: actuator limits and lag, noisy sensing (SPEC-free options).

The paper's model has unlimited, instant torque and perfect state feedback. These pytrees
are the per-scenario magnitudes of the realism options (vmappable, sweepable); a
`Scenario` holds `None` for an option that is off, so the paper's closed loop is compiled
without it. With "off" values (infinite limits, zero lag, zero noise) an option that is on
gives the same numbers as the paper's loop, bit for bit.

- `Actuators`: torque saturation |τ_w| ≤ `tau_w_max`, |τ_p| ≤ `tau_p_max` and a first-order
  motor lag τ̇ = (τ_cmd − τ) / `lag`, solved exactly over each step.
- `Sensing`: Gaussian noise on each state the controller reads, one key per scenario, a
  fresh sample per control instant; the noise reaches the controller only, never the plant
  or the metrics.

The control period (`SimConfig.control_every`) and the measurement delay in whole control
periods (`SimConfig.delay_periods`) are static settings of `SimConfig`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxchair._pytree import check_fields, pytree_dataclass
from jaxchair._validate import MAX_SEED, boolean, integer, number, numbers, table

ACTUATOR_NAMES: tuple[str, ...] = ("tau_w_max", "tau_p_max", "motor_lag")
"""Sweep / CLI names of the `Actuators` fields (`motor_lag` is `Actuators.lag`)."""

NOISE_NAMES: tuple[str, ...] = (
    "noise_theta_b",
    "noise_theta_w",
    "noise_theta_p",
    "noise_dtheta_b",
    "noise_dtheta_w",
    "noise_dtheta_p",
)
"""The `Sensing` standard deviations, one per state the controller reads."""

PUSH_NAMES: tuple[str, ...] = ("push_force", "push_start", "push_duration")
"""The `Push` fields: a horizontal force on the body's CoG, its start and its duration."""

REALISM_FIELDS: tuple[str, ...] = ACTUATOR_NAMES + NOISE_NAMES + PUSH_NAMES
"""The per-run realism magnitudes, by name: sweepable, and per scenario under `vmap`."""

REALISM_UNITS = {
    "tau_w_max": "N m",
    "tau_p_max": "N m",
    "motor_lag": "s",
    "noise_theta_b": "rad",
    "noise_theta_w": "rad",
    "noise_theta_p": "rad",
    "noise_dtheta_b": "rad/s",
    "noise_dtheta_w": "rad/s",
    "noise_dtheta_p": "rad/s",
    "push_force": "N",
    "push_start": "s",
    "push_duration": "s",
}
REALISM_LONG_NAMES = {
    "tau_w_max": "wheel torque limit τ_w,max",
    "tau_p_max": "pendulum torque limit τ_p,max",
    "motor_lag": "motor time constant T_m",
    **{name: f"measurement noise std of {name[6:]}" for name in NOISE_NAMES},
    "push_force": "push: horizontal force on the body's CoG",
    "push_start": "push: start time",
    "push_duration": "push: duration",
}


@pytree_dataclass
class Actuators:
    """Torque limits and motor lag of the chair's actuators (defaults: the paper's ideal).

    Arguments:
    - `tau_w_max`: limit of |τ_w| in N·m (both wheels together); `inf`: none.
    - `tau_p_max`: limit of |τ_p| in N·m (pendulum model only); `inf`: none.
    - `lag`: motor time constant T_m in s: the applied torque follows the saturated command
      as τ̇ = (sat(τ_cmd) − τ) / T_m, from τ = 0 at t = 0, solved exactly over each step
      (the plant's RK4 sees τ(t) at each stage); 0: the command is applied at once.

    The commanded torque is clipped to the limits; the applied one (after the lag) is what
    drives the plant, what the trajectory's `tau` and the `peak_abs_tau_*`, power and
    energy metrics report, and `saturated_fraction` counts the control instants at which a
    command exceeded its limit.
    """

    tau_w_max: Any = math.inf
    tau_p_max: Any = math.inf
    lag: Any = 0.0

    RULES: ClassVar[dict[str, str]] = {
        "tau_w_max": "limit",
        "tau_p_max": "limit",
        "lag": "nonnegative",
    }
    """Each field's validation rule (`jaxchair._pytree.RULE_TESTS`): a limit is >= 0, NaN
    refused, +inf none; refused here when concrete, flagged by `input_validity` when traced."""

    def __post_init__(self) -> None:
        check_fields(self, self.RULES)

    def limits(self, n_inputs: int, dtype: Any) -> Array:
        """[τ_w,max] or [τ_w,max, τ_p,max] as an array of `dtype`."""
        return jnp.stack([jnp.asarray(self.tau_w_max, dtype), jnp.asarray(self.tau_p_max, dtype)])[
            :n_inputs
        ]


def sensing_key(seed: int, index: Any = 0) -> Array:
    """The noise key of scenario `index` under seed `seed`: fold_in(key(seed), index).

    A sweep gives scenario i the key `sensing_key(noise_seed, i)`; `Sensing(key=seed)`
    and `jaxchair simulate --noise-seed S` use index 0.
    """
    return jax.random.fold_in(jax.random.key(seed), index)


@pytree_dataclass
class Sensing:
    """Gaussian measurement noise on the states the controller reads (default: none).

    Arguments:
    - `noise_theta_b`, `noise_theta_w`, `noise_theta_p`: standard deviations of the noise
      on θ_b, θ_w, θ_p (rad); `noise_dtheta_b`, `noise_dtheta_w`, `noise_dtheta_p`: on their
      rates (rad/s). The conventional model has no θ_p: its two are unused.
    - `key`: a `jax.random.key`, or an integer seed (then `sensing_key(seed, 0)`).

    At control instant k (step index k) the controller reads x + σ ⊙ n with
    n ~ N(0, I) drawn from `fold_in(key, k)`: reproducible from the key, independent from
    instant to instant and from scenario to scenario (each has its own key). The draw has
    six entries in the order above whatever the model, so two models share the noise on
    the states they share, and is drawn in float64 (where JAX has it) and rounded, so a
    float32 run reads the float64 run's noise. A zero σ leaves its state exactly as it is.
    """

    noise_theta_b: Any = 0.0
    noise_theta_w: Any = 0.0
    noise_theta_p: Any = 0.0
    noise_dtheta_b: Any = 0.0
    noise_dtheta_w: Any = 0.0
    noise_dtheta_p: Any = 0.0
    key: Any = None

    RULES: ClassVar[dict[str, str]] = dict.fromkeys(NOISE_NAMES, "nonnegative")
    """Each noise level's validation rule (`jaxchair._pytree.RULE_TESTS`)."""

    def __post_init__(self) -> None:
        check_fields(self, self.RULES)
        key = self.key
        if key is None:
            key = 0
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            if not 0 <= key <= 2**32 - 1:
                raise ValueError(
                    f"Sensing.key: a seed must be an integer in [0, 2^32), got {key!r}"
                )
            object.__setattr__(self, "key", sensing_key(int(key)))
        elif not (hasattr(key, "dtype") and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key)):
            raise ValueError(f"Sensing.key: expected jax.random.key(...) or a seed, got {key!r}")


@pytree_dataclass
class Push:
    """Pushes on the chair: horizontal forces on the body's centre of gravity (SPEC,
    "Beyond the paper"), as pulses.

    Arguments:
    - `force`: each pulse's force in N (+ forward, in the +θ_w direction).
    - `start`: when each pulse starts (s).
    - `duration`: how long each lasts (s); a nonzero pulse must last at least one step
      (`check_push_timing`).

    Each field is a number (one pulse) or a 1-D array of pulses; the pulses add. A pulse
    acts on [start, start + duration), evaluated at each RK4 stage's own time: it is a
    known function of time, not a held input, and it reaches the plant as the generalized
    forces Q_i = F ∂x_b/∂q_i (`jaxchair.physics.push_force`). The controller is not told.
    """

    force: Any = 0.0
    start: Any = 0.0
    duration: Any = 0.0

    RULES: ClassVar[dict[str, str]] = {
        "force": "finite",
        "start": "nonnegative",
        "duration": "nonnegative",
    }
    """Each field's validation rule (`jaxchair._pytree.RULE_TESTS`); the timing rule that
    also needs the step is `short_pushes`."""

    def __post_init__(self) -> None:
        for name in self.RULES:  # a list of pulses is one array leaf, not a pytree of them
            if isinstance(value := getattr(self, name), (list, tuple)):
                object.__setattr__(self, name, np.asarray(value, dtype=float))
        check_fields(self, self.RULES)


def push_at(push: Push, t: Array) -> Array:
    """The total push force at time `t`: Σ force_i over the pulses on at t."""
    on = (t >= push.start) & (t < push.start + push.duration)
    return jnp.sum(jnp.where(on, jnp.asarray(push.force, t.dtype), jnp.zeros((), t.dtype)))


def short_pushes(force: Any, duration: Any, dt: float) -> Any:
    """Which pulses are nonzero but shorter than the step `dt`, elementwise (NumPy or JAX
    arrays): the pushes `check_push_timing` refuses and `input_validity` flags."""
    return (force != 0) & (duration < dt)


def check_push_timing(values: dict[str, Any], dt: float) -> None:
    """Refuse a nonzero pulse shorter than the step `dt`: RK4 samples the force at its
    stage instants only (start, midpoint, end), so a shorter pulse could be missed whole.
    `values` holds `push_force`, `push_duration` (numbers or arrays; missing: no push)."""
    force = np.asarray(values.get("push_force", 0.0), dtype=float)
    duration = np.asarray(values.get("push_duration", 0.0), dtype=float)
    short = short_pushes(force, duration, dt)
    if np.any(short):
        worst = float(np.min(np.broadcast_to(duration, short.shape)[short]))
        raise ValueError(
            f"push_duration: a push of {worst:g} s is shorter than the step dt = {dt:g} s; "
            "RK4 samples the force at its stage instants and could miss it: give a "
            "duration >= dt"
        )


class RealismObjects(NamedTuple):
    """What the closed loop runs for a scenario's realism options, `None` where off."""

    actuators: Actuators | None
    sensing: Sensing | None
    push: Push | None = None


def realism_objects(
    values: dict[str, Any], actuators: bool, noise: bool, key: Any = None, push: bool = False
) -> RealismObjects:
    """The one codec from option names to the closed loop's objects: `Actuators`,
    `Sensing` and `Push` from the names of `REALISM_FIELDS` (missing ones off), or `None`
    where the option is not compiled in (`actuators`, `noise`, `push` false). `values` may
    hold tracers (a swept magnitude inside a vmapped rollout); `key` is the noise key
    (default seed 0)."""
    act = None
    if actuators:
        act = Actuators(
            tau_w_max=values.get("tau_w_max", math.inf),
            tau_p_max=values.get("tau_p_max", math.inf),
            lag=values.get("motor_lag", 0.0),
        )
    sensing = None
    if noise:
        stds = {n: values.get(n, 0.0) for n in NOISE_NAMES}
        sensing = Sensing(**stds, key=0 if key is None else key)
    pulses = None
    if push:
        pulses = Push(
            force=values.get("push_force", 0.0),
            start=values.get("push_start", 0.0),
            duration=values.get("push_duration", 0.0),
        )
    return RealismObjects(act, sensing, pulses)


def check_realism(values: dict[str, Any], dt: float | None = None) -> None:
    """Validate realism magnitudes by their names (`tau_w_max`, `motor_lag`,
    `noise_theta_b`, `push_force`, ...; missing ones are off), as `Actuators`, `Sensing`
    and `Push` would, without making a PRNG key (which would start JAX's backend before a
    command has configured it); with the step `dt`, also the pushes' timing
    (`check_push_timing`)."""
    realism_objects(values, actuators=True, noise=False, push=True)
    stds = object.__new__(Sensing)  # the fields only: no key
    for name in NOISE_NAMES:
        object.__setattr__(stds, name, values.get(name, 0.0))
    check_fields(stds, Sensing.RULES)
    if dt is not None:
        check_push_timing(values, dt)


@dataclasses.dataclass(frozen=True)
class Realism:
    """Every departure from the paper's ideal chair that a run can take, by its one name.

    Plain data (JSON-exact, the same names as the sweep axes, the TOML keys and the command
    line's flags); `realism_objects` turns it into what the closed loop runs. The control
    period and the measurement delay are `SimConfig`'s (they set the compiled loop).

    Arguments:
    - `tau_w_max`, `tau_p_max`: torque limits in N·m (`inf`: none).
    - `motor_lag`: motor time constant T_m in s (0: none).
    - `noise_theta_b`, ..., `noise_dtheta_p`: measurement-noise standard deviations.
    - `push_force`, `push_start`, `push_duration`: pushes on the body's CoG (`Push`): a
      number each (one pulse) or equal-length tuples (several pulses; a swept push name
      sets that field of every pulse). No push while `push_force` is 0.
    - `noise_seed`: run i's noise key is `sensing_key(noise_seed, i)`.
    - `motor_reaction`: the wheel motor's reaction torque acts on the body (SPEC option).
    - `plant_deltas`: additive plant-only parameter changes, e.g. `{"b_w": 0.05}` (friction
      the controllers do not know of).
    """

    tau_w_max: float = math.inf
    tau_p_max: float = math.inf
    motor_lag: float = 0.0
    noise_theta_b: float = 0.0
    noise_theta_w: float = 0.0
    noise_theta_p: float = 0.0
    noise_dtheta_b: float = 0.0
    noise_dtheta_w: float = 0.0
    noise_dtheta_p: float = 0.0
    push_force: float | tuple[float, ...] = 0.0
    push_start: float | tuple[float, ...] = 0.0
    push_duration: float | tuple[float, ...] = 0.0
    noise_seed: int = 0
    motor_reaction: bool = False
    plant_deltas: dict[str, float] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in PUSH_NAMES:
            object.__setattr__(self, name, _pulses(name, getattr(self, name)))
        lengths = {len(v) for n in PUSH_NAMES if isinstance(v := getattr(self, n), tuple)}
        if len(lengths) > 1:
            raise ValueError(
                f"realism: push_force, push_start, push_duration list one value per pulse: "
                f"lengths {sorted(lengths)} differ"
            )
        for name in ACTUATOR_NAMES + NOISE_NAMES:
            value = getattr(self, name)
            limit = name in ACTUATOR_NAMES[:2]  # a torque limit may be inf: no limit
            if limit and isinstance(value, (float, np.floating)) and value == math.inf:
                object.__setattr__(self, name, math.inf)
                continue
            object.__setattr__(self, name, number(f"realism: {name}", value, low=0.0))
        object.__setattr__(
            self, "noise_seed", integer("realism: noise_seed", self.noise_seed, high=MAX_SEED)
        )
        object.__setattr__(
            self, "motor_reaction", boolean("realism: motor_reaction", self.motor_reaction)
        )
        from jaxchair.physics import PARAM_NAMES  # the plant's names, checked here once

        deltas = numbers(
            "realism: plant_deltas", table("realism: plant_deltas", self.plant_deltas, PARAM_NAMES)
        )
        object.__setattr__(self, "plant_deltas", deltas)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Realism:
        """The `Realism` of a table of option names (a TOML or JSON document, a CLI's
        flags); an unknown name is refused, naming the known ones."""
        known = [f.name for f in dataclasses.fields(cls)]
        return cls(**table("realism", values, known))

    def to_dict(self) -> dict[str, Any]:
        """The options that differ from the paper's chair, by name (`from_dict` inverts it)."""
        ideal = Realism()
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if getattr(self, f.name) != getattr(ideal, f.name)
        }

    @property
    def magnitudes(self) -> dict[str, float]:
        """The per-run magnitudes that are set (actuators, noise), by name: what a sweep's
        `fixed` table takes."""
        return {n: v for n, v in self.to_dict().items() if n in REALISM_FIELDS}

    @property
    def has_actuators(self) -> bool:
        return any(n in ACTUATOR_NAMES for n in self.magnitudes)

    @property
    def has_noise(self) -> bool:
        return any(n in NOISE_NAMES for n in self.magnitudes)

    @property
    def has_push(self) -> bool:
        return "push_force" in self.magnitudes

    def objects(self, index: Any = 0) -> RealismObjects:
        """`(actuators, sensing, push)` of run `index` (its noise key), `None` where off."""
        key = sensing_key(self.noise_seed, index) if self.has_noise else None
        return realism_objects(
            self.magnitudes, self.has_actuators, self.has_noise, key, push=self.has_push
        )


def _pulses(name: str, value: Any) -> float | tuple[float, ...]:
    """A push field: a number, or a list of numbers (one per pulse) as a tuple."""
    low = None if name == "push_force" else 0.0
    if isinstance(value, (list, tuple)):
        if not value:
            raise ValueError(f"realism: {name}: an empty list of pulses")
        return tuple(number(f"realism: {name}[{i}]", v, low=low) for i, v in enumerate(value))
    return number(f"realism: {name}", value, low=low)
