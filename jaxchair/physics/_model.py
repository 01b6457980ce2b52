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


@pytree_dataclass
class ChairState:
    """State x = [q, q̇] of a wheelchair model.

    Arguments:
    - `q`: generalized coordinates, [θ_b, θ_w] (conventional) or [θ_b, θ_w, θ_p] (pendulum).
    - `dq`: their time derivatives.
    """

    q: Any
    dq: Any


class Model(NamedTuple):
    """A wheelchair model as pure functions of `(q, q̇, params)`.

    Fields:
    - `name`: `"conventional"` or `"pendulum"`.
    - `n_dof`, `n_inputs`: number of coordinates and of actuator torques.
    - `dynamics_terms(q, dq, params) -> (M, H, G)`: Eq. 2's matrices, closed form.
    - `generalized_force(torques, params) -> Q`: actuator torques mapped to Eq. 2's Q.
    - `acceleration(q, dq, torques, params, trig=None) -> q̈`: Eq. 7, solved in closed form;
      `trig` optionally supplies `trig(q)` computed elsewhere (see `fusion_barrier`).
    - `trig(q)`: the sines and cosines the model's terms need.
    - `kinetic_energy(q, dq, params)`, `potential_energy(q, params)`: the paper's T, U.
    - `motor_reaction`: whether the wheel motor's reaction torque acts on the body.
    - `friction_force(dq, params) -> Q_f`: the generalized force of the viscous friction
      at the wheel axle and the pendulum joint (`PhysicalParams.b_w`, `b_p`; zero by
      default). `acceleration` adds it to Q; `dynamics_terms` stays the paper's M, H, G
      (friction is not part of the Lagrangian), and so do the paper's controllers, which
      therefore do not compensate it.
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


def forward_dynamics(
    model: Model, state: ChairState, torques: Array, params: PhysicalParams
) -> Array:
    """q̈ = M⁻¹(q) (Q + Q_f − H − G) (Eq. 7, plus friction), in closed form
    (`model.acceleration`)."""
    return model.acceleration(state.q, state.dq, torques, params)


def total_energy(model: Model, state: ChairState, params: PhysicalParams) -> Array:
    """T + U, conserved when no torque and no friction acts."""
    return model.kinetic_energy(state.q, state.dq, params) + model.potential_energy(state.q, params)


def lagrangian_terms(
    model: Model, q: Array, dq: Array, params: PhysicalParams
) -> tuple[Array, Array, Array]:
    """M, H, G from the Euler–Lagrange equation (Eq. 1) by autodiff of the paper's T and U.

    d/dt ∂T/∂q̇ − ∂T/∂q + ∂U/∂q = Q gives M = ∂²T/∂q̇², H = (∂²T/∂q̇∂q) q̇ − ∂T/∂q,
    G = ∂U/∂q. Independent of the closed forms: used to prove them right.
    """

    def kinetic(q_, dq_):
        return model.kinetic_energy(q_, dq_, params)

    mass = jax.hessian(kinetic, argnums=1)(q, dq)
    dT_ddq_dq = jax.jacfwd(jax.grad(kinetic, argnums=1), argnums=0)(q, dq)
    coriolis = dT_ddq_dq @ dq - jax.grad(kinetic, argnums=0)(q, dq)
    gravity = jax.grad(lambda q_: model.potential_energy(q_, params))(q)
    return mass, coriolis, gravity
