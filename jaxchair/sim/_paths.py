"""The sensor and actuator paths as chains of small stages (in the manner of optax).

A `Stage` is a pair of pure functions: `init(x, tick) -> (y, state)` at t = 0 and
`apply(x, state, tick) -> (y, state)` afterwards, `tick` the step index and the control
instant. `chain(*stages)` runs them in order and carries a tuple of their states, so the
closed loop holds one path state per path and knows nothing of the options in it.

- Sensor path (run at control instants, from the plant's state to what the controller
  reads): `noise(sensing)`, then `delay(periods)`.
- Actuator path (run every step, from the held command to the torque the plant sees):
  `saturation(actuators)`, then `lag(actuators, dt)`; its output is the torque at RK4's
  stage instants (start, midpoint, end) and whether a limit was exceeded.

The paper's loop is the empty chain on both paths.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from jaxchair.physics import ChairState
from jaxchair.sim._realism import Actuators, Sensing, lag_path, measure, saturate


class Tick(NamedTuple):
    """Where a stage runs: the step index and the control instant (step // every)."""

    step: Array
    instant: Array


class Stage(NamedTuple):
    """One stage of a signal path: `init(x, tick) -> (y, state)`, `apply(x, state, tick)`."""

    init: Callable[[Any, Tick], tuple[Any, Any]]
    apply: Callable[[Any, Any, Tick], tuple[Any, Any]]


def chain(*stages: Stage) -> Stage:
    """The stages in order, each fed the previous one's output; the state is a tuple."""

    def init(x: Any, tick: Tick) -> tuple[Any, tuple]:
        states = []
        for stage in stages:
            x, state = stage.init(x, tick)
            states.append(state)
        return x, tuple(states)

    def apply(x: Any, states: tuple, tick: Tick) -> tuple[Any, tuple]:
        new = []
        for stage, state in zip(stages, states, strict=True):
            x, state = stage.apply(x, state, tick)
            new.append(state)
        return x, tuple(new)

    return Stage(init=init, apply=apply)


def noise(sensing: Sensing) -> Stage:
    """Gaussian measurement noise, a fresh draw per control instant from `sensing.key`."""

    def apply(x: ChairState, state: None, tick: Tick) -> tuple[ChairState, None]:
        return measure(x, sensing, tick.step), None

    return Stage(init=lambda x, tick: apply(x, None, tick), apply=apply)


def delay(periods: int) -> Stage:
    """The reading of `periods` control instants earlier (x(0)'s until then): a ring
    buffer whose slot i holds the reading of control instant ≡ i (mod `periods`)."""

    def init(x: Any, tick: Tick) -> tuple[Any, Any]:
        return x, jax.tree_util.tree_map(lambda v: jnp.broadcast_to(v, (periods, *v.shape)), x)

    def apply(x: Any, history: Any, tick: Tick) -> tuple[Any, Any]:
        slot = tick.instant % periods
        seen = jax.tree_util.tree_map(lambda h: h[slot], history)
        return seen, jax.tree_util.tree_map(lambda h, m: h.at[slot].set(m), history, x)

    return Stage(init=init, apply=apply)


def sensor_path(sensing: Sensing | None, delay_periods: int) -> Stage | None:
    """The chain from the plant's state to the controller's reading; `None`: it reads the
    state itself (the paper)."""
    stages = ([noise(sensing)] if sensing is not None else []) + (
        [delay(delay_periods)] if delay_periods > 0 else []
    )
    return chain(*stages) if stages else None


class Drive(NamedTuple):
    """The actuator path's output: the torque at RK4's stage instants, and whether the
    command exceeded a limit."""

    stages: tuple[Array, Array, Array]
    exceeded: Array


def saturation(actuators: Actuators) -> Stage:
    """The command clipped to |τ| ≤ the limits (`Actuators.tau_w_max`, `tau_p_max`)."""

    def apply(command: Array, state: None, tick: Tick) -> tuple[tuple[Array, Array], None]:
        return saturate(command, actuators), None

    return Stage(init=lambda command, tick: apply(command, None, tick), apply=apply)


def lag(actuators: Actuators, dt: Any) -> Stage:
    """First-order motor lag towards the clipped command, solved exactly over the step;
    the state is the torque applied at the step's start (zero at t = 0)."""

    def init(clipped: tuple[Array, Array], tick: Tick) -> tuple[Drive, Array]:
        zero = jnp.zeros_like(clipped[0])  # the motors start at rest
        return Drive(stages=(zero, zero, zero), exceeded=clipped[1]), zero

    def apply(clipped: tuple[Array, Array], applied: Array, tick: Tick) -> tuple[Drive, Array]:
        target, exceeded = clipped
        step_dt = jnp.asarray(dt, target.dtype)
        # The barrier keeps the lagged torques one value for all of RK4's stages.
        stages = jax.lax.optimization_barrier(lag_path(target, applied, actuators, step_dt))
        return Drive(stages=stages, exceeded=exceeded), stages[2]

    return Stage(init=init, apply=apply)


def actuator_path(actuators: Actuators | None, dt: Any) -> Stage | None:
    """The chain from the held command to the plant's torque; `None`: the command itself
    (the paper's unlimited, instant torque)."""
    if actuators is None:
        return None
    return chain(saturation(actuators), lag(actuators, dt))
