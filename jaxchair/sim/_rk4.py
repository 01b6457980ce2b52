"""The classical fourth-order Runge–Kutta step, and the plant's step under held or staged
torques (SPEC, "Simulation").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
from jax import Array

from jaxchair._xla.barriers import fusion_barrier
from jaxchair.physics import ChairState, Model, PhysicalParams, push_force


def rk4_step(vector_field: Callable[[Any], Any], x: Any, dt: Any) -> Any:
    """One classical Runge–Kutta step of `dx/dt = vector_field(x)` for a pytree `x`."""
    return _rk4_staged(lambda x, _stage: vector_field(x), x, dt)


def _rk4_staged(vector_field: Callable[[Any, int], Any], x: Any, dt: Any) -> Any:
    """`rk4_step` of `vector_field(x, stage)`, stage 0 / 1 / 2 at the step's start, midpoint
    and end (for inputs that vary over the step)."""

    def axpy(a: Any, k: Any) -> Any:
        return jax.tree_util.tree_map(lambda xi, ki: xi + a * ki, x, k)

    k1 = vector_field(x, 0)
    k2 = vector_field(axpy(dt / 2, k1), 1)
    k3 = vector_field(axpy(dt / 2, k2), 1)
    k4 = vector_field(axpy(dt, k3), 2)
    return jax.tree_util.tree_map(
        lambda xi, a, b, c, d: xi + dt / 6 * (a + 2 * b + 2 * c + d), x, k1, k2, k3, k4
    )


def plant_step(
    model: Model,
    state: ChairState,
    torques: Array,
    params: PhysicalParams,
    dt: Any,
    barrier: Any = None,
    push: tuple[Array, Array, Array] | None = None,
) -> ChairState:
    """Advance the plant one RK4 step of `dt` with `torques` held constant.

    `torques`: an array held over the step, or a tuple `(start, midpoint, end)` of the
    torque at RK4's stage instants (a lagged motor's torque varies over the step).

    `barrier`: an unbatched, always-true traced boolean (the closed loop passes
    `step >= 0`) behind which each stage's sines and cosines are computed once
    (`fusion_barrier`); `None` computes them inline. Same numbers either way.

    `push`: the horizontal push on the body's CoG (N) at RK4's stage instants, or `None`;
    each stage turns it into generalized forces at its own state (`push_force`).
    """
    stages = torques if isinstance(torques, tuple) else (torques, torques, torques)

    def vector_field(x: ChairState, stage: int) -> ChairState:
        trig = fusion_barrier(barrier, model.trig, x.q)
        external = None if push is None else push_force(model, x.q, push[stage], params)
        acc = model.acceleration(x.q, x.dq, stages[stage], params, trig, external=external)
        return ChairState(q=x.dq, dq=acc)

    return _rk4_staged(vector_field, state, dt)
