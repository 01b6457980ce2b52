"""The sensor and actuator paths as chains of small stages (in the manner of optax).

A `Stage` is a pair of pure functions: `init(x, tick) -> (y, state)` at t = 0 and
`apply(x, state, tick) -> (y, state)` afterwards, `tick` the step index and the control
instant. `chain(*stages)` runs them in order and carries a tuple of their states, so the
closed loop holds one path state per path and knows nothing of the options in it;
`stateless(fn)` makes a stage of a function `fn(x, tick) -> y`.

- Sensor path (run at control instants, from the plant's `ChairState` to what the
  controller reads): `noise(sensing)`, then `delay(periods)`.
- Actuator path (run every step, from the held command to the torque the plant sees):
  `saturation(actuators)`, then `lag(actuators, dt)`; its output is a `Drive`, the torque
  at RK4's stage instants (start, midpoint, end) and whether a limit was exceeded.

The paper's loop is the empty chain on both paths. `closed_loop(..., sensor=...,
actuator=...)` takes a user's own chains in place of a scenario's (`sensor_path`,
`actuator_path`). The stages' arithmetic is here too: `measure`, `saturate`, `lag_path`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from jaxchair.physics import ChairState
from jaxchair.sim._names import NOISE_NAMES
from jaxchair.sim._objects import Actuators, Sensing


class Tick(NamedTuple):
    """Where a stage runs: the step index and the control instant (step // every)."""

    step: Array
    instant: Array


class Stage(NamedTuple):
    """One stage of a signal path: `init(x, tick) -> (y, state)`, `apply(x, state, tick)`.

    Both are pure and traceable; `state` is a pytree of arrays (the scan carries it), or
    `None` for a stage without state. `init` runs at t = 0, `apply` at every later run of
    its path (a sensor stage at control instants, an actuator stage every step).
    """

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


def stateless(fn: Callable[[Any, Tick], Any]) -> Stage:
    """A stage without state: `fn(x, tick) -> y` at t = 0 and at every later run.

    Arguments:
    - `fn`: a pure, traceable function of the path's signal and the `Tick`.
    """

    def apply(x: Any, state: None, tick: Tick) -> tuple[Any, None]:
        return fn(x, tick), None

    return Stage(init=lambda x, tick: apply(x, None, tick), apply=apply)


def noise(sensing: Sensing) -> Stage:
    """Gaussian measurement noise, a fresh draw per control instant from `sensing.key`
    (`measure`)."""
    return stateless(lambda x, tick: measure(x, sensing, tick.step))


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
    """A scenario's chain from the plant's state to the controller's reading: `noise`
    where `sensing`, then `delay` where `delay_periods` > 0; `None`: it reads the state
    itself (the paper)."""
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
    """The command clipped to |τ| ≤ the limits (`Actuators.tau_w_max`, `tau_p_max`); its
    output is `(clipped, exceeded)`, what `lag` takes (`saturate`)."""
    return stateless(lambda command, tick: saturate(command, actuators))


def lag(actuators: Actuators, dt: Any) -> Stage:
    """First-order motor lag towards the clipped command (`saturation`'s output), solved
    exactly over the step (`lag_path`); its output is a `Drive`, its state the torque
    applied at the step's start (zero at t = 0)."""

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
    """A scenario's chain from the held command to the plant's torque: `saturation`, then
    `lag`, where `actuators`; `None`: the command itself (the paper's unlimited, instant
    torque)."""
    if actuators is None:
        return None
    return chain(saturation(actuators), lag(actuators, dt))


def measure(state: ChairState, sensing: Sensing | None, step: Array) -> ChairState:
    """What the controller reads at step index `step`: `state`, plus noise if `sensing`."""
    if sensing is None:
        return state
    n = state.q.shape[-1]
    dtype = state.q.dtype
    # Drawn at the widest float JAX has, then rounded: a float32 run sees the float64
    # run's noise (to rounding), so the two differ by precision, not by realisation.
    wide = jnp.result_type(float)
    z = jax.random.normal(jax.random.fold_in(sensing.key, step), (6,), dtype=wide).astype(dtype)
    stds = [jnp.asarray(getattr(sensing, name), dtype) for name in NOISE_NAMES]

    def noisy(x: Array, std: list[Array], draw: Array) -> Array:
        std_ = jnp.stack(std[:n])
        return jnp.where(std_ == 0, x, x + std_ * draw[:n])  # σ = 0: exactly x

    return ChairState(q=noisy(state.q, stds[:3], z[:3]), dq=noisy(state.dq, stds[3:], z[3:]))


def saturate(command: Array, actuators: Actuators) -> tuple[Array, Array]:
    """The command clipped to the limits, and whether any entry exceeded its limit."""
    limits = actuators.limits(command.shape[-1], command.dtype)
    return jnp.clip(command, -limits, limits), jnp.any(jnp.abs(command) > limits)


def lag_path(
    target: Array, applied: Array, actuators: Actuators, dt: Array
) -> tuple[Array, Array, Array]:
    """The applied torque at a step's start, midpoint and end (RK4's stage instants).

    Exact solution of τ̇ = (target − τ) / T_m from τ(0) = `applied` with `target` held:
    τ(s) = target + (applied − target) e^(−s/T_m); T_m = 0 gives `target` throughout.
    """
    lag = jnp.asarray(actuators.lag, target.dtype)
    on = lag > 0
    safe = jnp.where(on, lag, 1.0)
    limits = actuators.limits(target.shape[-1], target.dtype)

    def at(s: Array) -> Array:
        lagged = target + (applied - target) * jnp.exp(-s / safe)
        # Clipped again so that rounding can never leave the limits.
        return jnp.where(on, jnp.clip(lagged, -limits, limits), target)

    return jnp.where(on, applied, target), at(dt / 2), at(dt)
