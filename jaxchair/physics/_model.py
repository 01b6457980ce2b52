"""The model protocol: a wheelchair model as a NamedTuple of pure functions, its state, and
the model-independent paths (forward dynamics, energy, the autodiff Lagrangian).

Both models are written `M(q) q̈ + H(q, q̇) + G(q) = Q` (Eq. 2).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
from jax import Array

from jaxchair._pytree import pytree_dataclass
from jaxchair.physics._params import PhysicalParams
from jaxchair.physics._world import horizontal_force


@pytree_dataclass
class ChairState:
    """State x = [q, q̇] of a wheelchair model.

    Arguments:
    - `q`: generalized coordinates, [θ_b, θ_w] (conventional) or [θ_b, θ_w, θ_p] (pendulum).
    - `dq`: their time derivatives.
    """

    q: Any
    dq: Any


class RigidBody(NamedTuple):
    """One rigid body of a model, for the kinematic (world-frame) energies.

    Fields: `point` (its key in `Model.positions`), `mass` and `inertia` (the
    `PhysicalParams` field names), `rate` (the coordinates whose rates add up to its
    absolute angular rate) and `count` (how many identical ones: 2 wheels).
    """

    point: str
    mass: str
    inertia: str
    rate: tuple[int, ...]
    count: int = 1


class Model(NamedTuple):
    """A wheelchair model as pure functions of `(q, q̇, params)`.

    Fields:
    - `name`: `"conventional"` or `"pendulum"`.
    - `n_dof`, `n_inputs`: number of coordinates and of actuator torques.
    - `dynamics_terms(q, dq, params) -> (M, H, G)`: Eq. 2's matrices, closed form.
    - `generalized_force(torques, params) -> Q`: actuator torques mapped to Eq. 2's Q.
    - `acceleration(q, dq, torques, params, trig=None, external=None) -> q̈`: Eq. 7,
      solved in closed form; `trig` optionally supplies `trig(q)` computed elsewhere (see
      `fusion_barrier`), `external` a further generalized force (a push, `push_force`).
    - `trig(q)`: the sines and cosines the model's terms need.
    - `kinetic_energy(q, dq, params)`, `potential_energy(q, params)`: the paper's T, U.
    - `motor_reaction`: whether the wheel motor's reaction torque acts on the body.
    - `friction_force(dq, params) -> Q_f`: the generalized force of the viscous friction
      at the wheel axle and the pendulum joint (`PhysicalParams.b_w`, `b_p`; zero by
      default). `acceleration` adds it to Q; `dynamics_terms` stays the paper's M, H, G
      (friction is not part of the Lagrangian), and so do the paper's controllers, which
      therefore do not compensate it.
    - `positions(q, params) -> {name: (x, y)}`: each body's centre of gravity in the world
      frame (x forward, y up; SPEC, "Beyond the paper"), with the slope and the lean.
    - `bodies`: the `RigidBody`s that `positions` names, for `kinematic_energies`.
    """

    name: str
    n_dof: int
    n_inputs: int
    dynamics_terms: Callable[[Array, Array, PhysicalParams], tuple[Array, Array, Array]]
    generalized_force: Callable[[Array, PhysicalParams], Array]
    acceleration: Callable[..., Array]
    trig: Callable[[Array], tuple]
    kinetic_energy: Callable[[Array, Array, PhysicalParams], Array]
    potential_energy: Callable[[Array, PhysicalParams], Array]
    motor_reaction: bool = False
    friction_force: Callable[[Array, PhysicalParams], Array] | None = None
    positions: Callable[[Array, PhysicalParams], dict[str, Array]] | None = None
    bodies: tuple[RigidBody, ...] = ()


def forward_dynamics(
    model: Model,
    state: ChairState,
    torques: Array,
    params: PhysicalParams,
    external: Array | None = None,
) -> Array:
    """q̈ = M⁻¹(q) (Q + Q_f + Q_ext − H − G) (Eq. 7, plus friction and an optional external
    generalized force such as a push), in closed form (`model.acceleration`)."""
    return model.acceleration(state.q, state.dq, torques, params, external=external)


def push_force(model: Model, q: Array, force: Any, params: PhysicalParams) -> Array:
    """The generalized forces of a horizontal push `force` (N, + forward) on the body's
    centre of gravity: Q_i = F ∂x_b/∂q_i, from `model.positions` by `jax.jacfwd` (SPEC,
    "Beyond the paper")."""
    return horizontal_force(lambda q_: model.positions(q_, params)["body"], q, force)


def total_energy(model: Model, state: ChairState, params: PhysicalParams) -> Array:
    """T + U, conserved when no torque and no friction acts."""
    return model.kinetic_energy(state.q, state.dq, params) + model.potential_energy(state.q, params)


def kinematic_energies(
    model: Model, q: Array, dq: Array, params: PhysicalParams
) -> tuple[Array, Array]:
    """T and U from first principles: each body's world-frame position (`model.positions`),
    its velocity by `jax.jvp`, T = Σ ½ m |ṗ|² + ½ J ω², U = Σ m g y.

    Independent of the closed forms `model.kinetic_energy` and `model.potential_energy`.
    """
    position, velocity = jax.jvp(lambda q_: model.positions(q_, params), (q,), (dq,))
    kinetic, potential = 0.0, 0.0
    for body in model.bodies:
        mass, inertia = getattr(params, body.mass), getattr(params, body.inertia)
        v = velocity[body.point]
        omega = sum(dq[i] for i in body.rate)
        kinetic += body.count * (0.5 * mass * (v[0] ** 2 + v[1] ** 2) + 0.5 * inertia * omega**2)
        potential += body.count * mass * params.g * position[body.point][1]
    return kinetic, potential


def lagrangian_terms(
    model: Model, q: Array, dq: Array, params: PhysicalParams
) -> tuple[Array, Array, Array]:
    """M, H, G from the Euler–Lagrange equation (Eq. 1) by autodiff of T and U computed from
    the world-frame positions (`kinematic_energies`).

    d/dt ∂T/∂q̇ − ∂T/∂q + ∂U/∂q = Q gives M = ∂²T/∂q̇², H = (∂²T/∂q̇∂q) q̇ − ∂T/∂q,
    G = ∂U/∂q. Independent of the closed forms: used to prove them right.
    """

    def kinetic(q_, dq_):
        return kinematic_energies(model, q_, dq_, params)[0]

    mass = jax.hessian(kinetic, argnums=1)(q, dq)
    dT_ddq_dq = jax.jacfwd(jax.grad(kinetic, argnums=1), argnums=0)(q, dq)
    coriolis = dT_ddq_dq @ dq - jax.grad(kinetic, argnums=0)(q, dq)
    gravity = jax.grad(lambda q_: kinematic_energies(model, q_, dq, params)[1])(q)
    return mass, coriolis, gravity
