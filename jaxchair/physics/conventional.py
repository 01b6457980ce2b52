"""The conventional 2-DOF wheelchair of Section 3.1, in closed form.

q = [θ_b, θ_w]; inputs [τ_w]. Eq. 2's M, H, G entries are `conventional_coefficients`;
Eq. 7's q̈ = M⁻¹ (Q − H − G) is `conventional().acceleration`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from jaxchair._xla.linalg import symmetric_solve_2x2
from jaxchair._xla.sincos import sincos
from jaxchair.physics._forces import _axle_friction, _wheel_force
from jaxchair.physics._model import Model
from jaxchair.physics._params import PhysicalParams


class ConventionalCoefficients(NamedTuple):
    """The nonzero entries of Section 3.1's M, H, G (H1 = G2 = 0), as scalars."""

    m11: Array
    m12: Array
    m22: Array
    h2: Array
    g1: Array


def conventional_trig(q: Array) -> tuple[Array, Array]:
    """(sin θ_b, cos θ_b): the only transcendentals of the conventional model."""
    return sincos(q[0])


def conventional_coefficients(
    q: Array, dq: Array, p: PhysicalParams, trig: tuple | None = None
) -> ConventionalCoefficients:
    """M, H, G entries of the conventional wheelchair (Section 3.1), q = [θ_b, θ_w]."""
    sin_b, cos_b = conventional_trig(q) if trig is None else trig
    return ConventionalCoefficients(
        m11=p.m_b * p.l**2 + p.J_b,
        m12=p.m_b * p.r * p.l * cos_b,
        m22=(2 * p.m_w + p.m_b) * p.r**2 + 2 * p.J_w,
        h2=-p.m_b * p.r * p.l * dq[0] ** 2 * sin_b,
        g1=-p.m_b * p.g * p.l * sin_b,
    )


def conventional_terms(q: Array, dq: Array, p: PhysicalParams) -> tuple[Array, Array, Array]:
    """M, H, G of the conventional wheelchair (Section 3.1) as matrices."""
    c = conventional_coefficients(q, dq, p)
    zero = jnp.zeros_like(c.m12)
    m11, m22 = c.m11 + zero, c.m22 + zero  # constants, broadcast for stacking
    mass = jnp.stack([jnp.stack([m11, c.m12]), jnp.stack([c.m12, m22])])
    return mass, jnp.stack([zero, c.h2]), jnp.stack([c.g1, zero])


def conventional_kinetic_energy(q: Array, dq: Array, p: PhysicalParams) -> Array:
    """T = 2 T_w + T_b (Section 3.1)."""
    dtheta_b, dtheta_w = dq[0], dq[1]
    wheel = 0.5 * p.m_w * p.r**2 * dtheta_w**2 + 0.5 * p.J_w * dtheta_w**2
    body = (
        0.5 * p.m_b * p.r**2 * dtheta_w**2
        + 0.5 * p.m_b * p.l**2 * dtheta_b**2
        + p.m_b * p.r * p.l * dtheta_w * dtheta_b * jnp.cos(q[0])
        + 0.5 * p.J_b * dtheta_b**2
    )
    return 2 * wheel + body


def conventional_potential_energy(q: Array, p: PhysicalParams) -> Array:
    """U = 2 U_w + U_b with U_w = 0, U_b = m_b g l cos θ_b (the seat above the axle)."""
    return p.m_b * p.g * p.l * jnp.cos(q[0])


def conventional_friction(dq: Array, p: PhysicalParams) -> Array:
    """Q_f of the conventional model: axle friction on θ̇_w − θ̇_b (`PhysicalParams.b_w`)."""
    # astype: with b_w = 0 the terms are Python zeros, which would not carry dq's dtype.
    return jnp.stack(_axle_friction(dq, p)).astype(dq.dtype)


def conventional(motor_reaction: bool = False) -> Model:
    """The conventional 2-DOF wheelchair (Section 3.1), driven by the wheel torque τ_w.

    Arguments:
    - `motor_reaction`: if true, the wheel motor's reaction torque acts on the body,
      Q = [−τ_w, τ_w]; the paper (default) neglects it, Q = [0, τ_w].
    """

    def generalized_force(torques: Array, p: PhysicalParams) -> Array:
        return jnp.stack(_wheel_force(torques[0], motor_reaction))

    def acceleration(
        q: Array, dq: Array, torques: Array, p: PhysicalParams, trig: tuple | None = None
    ) -> Array:
        c = conventional_coefficients(q, dq, p, trig)
        q1, q2 = _wheel_force(torques[0], motor_reaction)
        r1, r2 = _axle_friction(dq, p)
        f1, f2 = q1 + r1 - c.g1, q2 + r2 - c.h2  # Q + Q_f − H − G
        return jnp.stack(symmetric_solve_2x2(c.m11, c.m12, c.m22, f1, f2))

    return Model(
        name="conventional",
        n_dof=2,
        n_inputs=1,
        dynamics_terms=conventional_terms,
        generalized_force=generalized_force,
        acceleration=acceleration,
        trig=conventional_trig,
        kinetic_energy=conventional_kinetic_energy,
        potential_energy=conventional_potential_energy,
        motor_reaction=motor_reaction,
        friction_force=conventional_friction,
    )
