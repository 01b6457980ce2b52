"""What the closed loop runs for the realism options: `Actuators`, `Sensing`, `Push`.

The paper's model has unlimited, instant torque and perfect state feedback. These pytrees
are the per-scenario magnitudes of the realism options (vmappable, sweepable); a
`Scenario` holds `None` for an option that is off, so the paper's closed loop is compiled
without it. With "off" values (infinite limits, zero lag, zero noise) an option that is on
gives the same numbers as the paper's loop, bit for bit. `realism_objects` makes them from
the options' names.

- `Actuators`: torque saturation |τ_w| ≤ `tau_w_max`, |τ_p| ≤ `tau_p_max` and a first-order
  motor lag τ̇ = (τ_cmd − τ) / `lag`, solved exactly over each step.
- `Sensing`: Gaussian noise on each state the controller reads, one key per scenario, a
  fresh sample per control instant; the noise reaches the controller only, never the plant
  or the metrics.
- `Push`: pushes on the body's centre of gravity, as pulses (`push_at`).

The control period (`SimConfig.control_every`) and the measurement delay in whole control
periods (`SimConfig.delay_periods`) are static settings of `SimConfig`.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxchair._pytree import check_fields, pytree_dataclass
from jaxchair.sim._checks import object_rules
from jaxchair.sim._names import OBJECT_FIELDS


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

    RULES: ClassVar[dict[str, str]] = object_rules("Actuators")
    """Each field's validation rule (`REALISM_RULES`): a limit is >= 0, NaN refused, +inf
    none; refused here when concrete, flagged by `input_validity` when traced."""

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

    RULES: ClassVar[dict[str, str]] = object_rules("Sensing")
    """Each noise level's validation rule (`REALISM_RULES`)."""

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

    RULES: ClassVar[dict[str, str]] = object_rules("Push")
    """Each field's validation rule (`REALISM_RULES`); the timing rule that also needs the
    step is `short_pushes`."""

    def __post_init__(self) -> None:
        for name in self.RULES:  # a list of pulses is one array leaf, not a pytree of them
            if isinstance(value := getattr(self, name), (list, tuple)):
                object.__setattr__(self, name, np.asarray(value, dtype=float))
        check_fields(self, self.RULES)


def push_at(push: Push, t: Array) -> Array:
    """The total push force at time `t`: Σ force_i over the pulses on at t."""
    on = (t >= push.start) & (t < push.start + push.duration)
    return jnp.sum(jnp.where(on, jnp.asarray(push.force, t.dtype), jnp.zeros((), t.dtype)))


class RealismObjects(NamedTuple):
    """What the closed loop runs for a scenario's realism options, `None` where off."""

    actuators: Actuators | None
    sensing: Sensing | None
    push: Push | None = None


_OFF = {"tau_w_max": math.inf, "tau_p_max": math.inf}  # a missing magnitude: off (else 0)


def _fields(kind: str, values: dict[str, Any]) -> dict[str, Any]:
    """Object `kind`'s fields from the magnitudes by name (missing ones off)."""
    return {f: values.get(name, _OFF.get(name, 0.0)) for f, name in OBJECT_FIELDS[kind].items()}


def realism_objects(
    values: dict[str, Any], actuators: bool, noise: bool, key: Any = None, push: bool = False
) -> RealismObjects:
    """The one factory from option names to the closed loop's objects: `Actuators`,
    `Sensing` and `Push` from the names of `REALISM_FIELDS` (missing ones off), or `None`
    where the option is not compiled in (`actuators`, `noise`, `push` false: see
    `jaxchair.sim.stages_of`). `values` may hold tracers (a swept magnitude inside a
    vmapped rollout); `key` is the noise key (default seed 0)."""
    act = Actuators(**_fields("Actuators", values)) if actuators else None
    sensing = None
    if noise:
        sensing = Sensing(**_fields("Sensing", values), key=0 if key is None else key)
    pulses = Push(**_fields("Push", values)) if push else None
    return RealismObjects(act, sensing, pulses)
