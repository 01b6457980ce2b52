"""The 3-DOF wheelchair with the pendulum-like mass of Section 3.2 and Appendix A.

q = [θ_b, θ_w, θ_p] (θ_p relative to the body); inputs [τ_w, τ_p]. Appendix A's M, H, G
entries are `pendulum_coefficients`; Eq. 7 is `pendulum().acceleration`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
from jax import Array

from jaxchair._xla.linalg import symmetric_solve_3x3
from jaxchair._xla.products import add, product
from jaxchair._xla.sincos import sincos
from jaxchair.physics._forces import _axle_friction, _wheel_force
from jaxchair.physics._model import Model, RigidBody
from jaxchair.physics._params import PhysicalParams
from jaxchair.physics._registry import register_model
from jaxchair.physics._world import add_forces, angle_trig, offset_trig
from jaxchair.physics.conventional import (
    CONVENTIONAL_BODIES,
    climb_energy,
    conventional_kinetic_energy,
    conventional_positions,
    conventional_potential_energy,
)


class PendulumCoefficients(NamedTuple):
    """The entries of Appendix A's M (symmetric), H and G, as scalars; G2 is the slope's (a
    Python 0.0 on known-flat ground, the paper's G2 = 0)."""

    m11: Array
    m12: Array
    m13: Array
    m22: Array
    m23: Array
    m33: Array
    h1: Array
    h2: Array
    h3: Array
    g1: Array
    g3: Array
    g2: Any = 0.0


def pendulum_trig(q: Array) -> tuple[Array, Array, Array, Array]:
    """(sin θ_b, cos θ_b, sin θ_p, cos θ_p): the only transcendentals of the pendulum model."""
    return (*sincos(q[0]), *sincos(q[2]))


def pendulum_coefficients(
    q: Array, dq: Array, p: PhysicalParams, trig: tuple | None = None
) -> PendulumCoefficients:
    """M, H, G entries of the wheelchair with the pendulum-like mass (Appendix A).

    q = [θ_b, θ_w, θ_p], θ_p measured from link OP (relative to the body).
    """
    sin_b, cos_b, sin_p, cos_p = pendulum_trig(q) if trig is None else trig
    # Angle-sum identities: one sin/cos pair per angle, shared by every term.
    sin_bp = sin_b * cos_p + cos_b * sin_p
    cos_bp = cos_b * cos_p - sin_b * sin_p
    # Beyond the paper (SPEC): the body's CoG sits at θ_b + δ (lean), and the coupling to the
    # wheels sees every angle from the ground, + α (slope). Known zeros change nothing.
    sin_bd, _ = offset_trig(sin_b, cos_b, p.lean)
    sin_ba, cos_ba = offset_trig(sin_b, cos_b, p.slope)
    _, cos_bda = offset_trig(sin_b, cos_b, add(p.lean, p.slope))
    sin_bpa, cos_bpa = offset_trig(sin_bp, cos_bp, p.slope)
    dtheta_b, dtheta_p = dq[0], dq[2]
    m_b, m_p, m_w = p.m_b, p.m_p, p.m_w
    r, l, l_p, b, g = p.r, p.l, p.l_p, p.b, p.g
    # m_b l sin(θ_b + δ + α) + m_p b sin(θ_b + α) as the paper's (m_b l + m_p b) sin θ_b
    # plus a lean term added last: with δ = 0, traced or not, h2 keeps the paper's bits
    # (the term is an exact zero, and the paper's sum is formed, and contracted, as before).
    sin_d, cos_d = angle_trig(p.lean)
    lean_h2 = -product(m_b, l, sin_d, r, dtheta_b**2, cos_ba)
    # The joint offset b is zero in Table 2: `product` then leaves its terms out.
    return PendulumCoefficients(
        m11=m_b * l**2 + m_p * b**2 + m_p * l_p**2 - product(2, m_p, b, l_p, cos_p) + p.J_b + p.J_p,
        m12=m_b * r * l * cos_bda + product(m_p, r, b, cos_ba) - m_p * r * l_p * cos_bpa,
        m13=m_p * l_p**2 - product(m_p, b, l_p, cos_p) + p.J_p,
        m22=(m_b + m_p + 2 * m_w) * r**2 + 2 * p.J_w,
        m23=-m_p * r * l_p * cos_bpa,
        m33=m_p * l_p**2 + p.J_p,
        h1=product(m_p, b, l_p, dtheta_p**2 + 2 * dtheta_b * dtheta_p, sin_p),
        h2=add(
            -(m_b * l * cos_d + m_p * b) * r * dtheta_b**2 * sin_ba
            + m_p * r * l_p * (dtheta_b + dtheta_p) ** 2 * sin_bpa,
            lean_h2,
        ),
        h3=-product(m_p, b, l_p, dtheta_b**2, sin_p),
        g1=-m_b * g * l * sin_bd - product(m_p, g, b, sin_b) + m_p * g * l_p * sin_bp,
        g2=product(m_b + m_p + 2 * m_w, g, r, angle_trig(p.slope)[0]),
        g3=m_p * g * l_p * sin_bp,
    )


def pendulum_terms(q: Array, dq: Array, p: PhysicalParams) -> tuple[Array, Array, Array]:
    """M, H, G of the wheelchair with the pendulum-like mass (Appendix A) as matrices."""
    c = pendulum_coefficients(q, dq, p)
    zero = jnp.zeros_like(c.m12)
    m22, m33 = c.m22 + zero, c.m33 + zero  # constants, broadcast for stacking
    mass = jnp.stack(
        [
            jnp.stack([c.m11, c.m12, c.m13]),
            jnp.stack([c.m12, m22, c.m23]),
            jnp.stack([c.m13, c.m23, m33]),
        ]
    )
    return mass, jnp.stack([c.h1, c.h2, c.h3]), jnp.stack([c.g1, c.g2 + zero, c.g3])


def pendulum_positions(q: Array, p: PhysicalParams) -> dict[str, Array]:
    """World-frame CoGs (SPEC, "Beyond the paper"): the wheel's and the body's as in the
    conventional model, the pendulum's at O + b (sin θ_b, cos θ_b) − l' (sin(θ_b + θ_p),
    cos(θ_b + θ_p)): the joint P sits on the body's axis whatever the rider's lean."""
    points = conventional_positions(q, p)
    phi = q[0] + q[2]
    joint = points["wheel"] + p.b * jnp.stack([jnp.sin(q[0]), jnp.cos(q[0])])
    points["pendulum"] = joint - p.l_p * jnp.stack([jnp.sin(phi), jnp.cos(phi)])
    return points


PENDULUM_BODIES = (*CONVENTIONAL_BODIES, RigidBody("pendulum", "m_p", "J_p", rate=(0, 2)))


def pendulum_kinetic_energy(q: Array, dq: Array, p: PhysicalParams) -> Array:
    """T = 2 T_w + T_b + T_p (Section 3.2; the couplings to the wheels at the angles from
    the ground, + α)."""
    theta_b, theta_p = q[0], q[2]
    dtheta_b, dtheta_w, dtheta_p = dq[0], dq[1], dq[2]
    r, b, l_p = p.r, p.b, p.l_p
    rel = dtheta_b + dtheta_p
    t_p = (
        0.5
        * p.m_p
        * (
            r**2 * dtheta_w**2
            + b**2 * dtheta_b**2
            + 2 * r * b * dtheta_b * dtheta_w * jnp.cos(add(theta_b, p.slope))
            + l_p**2 * rel**2
            - 2 * r * l_p * dtheta_w * rel * jnp.cos(add(theta_b + theta_p, p.slope))
            - 2 * b * l_p * dtheta_b * rel * jnp.cos(theta_p)
        )
        + 0.5 * p.J_p * rel**2
    )
    return conventional_kinetic_energy(q[:2], dq[:2], p) + t_p


def pendulum_potential_energy(q: Array, p: PhysicalParams) -> Array:
    """U = 2 U_w + U_b + U_p, U_p = m_p g (b cos θ_b − l' cos(θ_p + θ_b)) (+ its climb,
    m_p g r θ_w sin α, on a slope)."""
    u_p = p.m_p * p.g * (p.b * jnp.cos(q[0]) - p.l_p * jnp.cos(q[2] + q[0]))
    return conventional_potential_energy(q[:2], p) + u_p + climb_energy(q, p, p.m_p)


def pendulum_friction(dq: Array, p: PhysicalParams) -> Array:
    """Q_f of the pendulum model: axle friction (`b_w`) and joint friction −b_p θ̇_p (θ_p is
    already the joint's relative angle, so the body's reaction needs no term of its own)."""
    # astype: with b_w = b_p = 0 the terms are Python zeros, which would not carry dq's dtype.
    return jnp.stack([*_axle_friction(dq, p), -product(p.b_p, dq[2])]).astype(dq.dtype)


@register_model("pendulum")
def pendulum(motor_reaction: bool = False) -> Model:
    """The proposed 3-DOF wheelchair with the pendulum-like mass (Section 3.2, Appendix A).

    Inputs are [τ_w, τ_p]; τ_p acts between body and pendulum (θ_p is relative).

    Arguments:
    - `motor_reaction`: if true, Q = [−τ_w, τ_w, τ_p]; default (the paper) Q = [0, τ_w, τ_p].
    """

    def generalized_force(torques: Array, p: PhysicalParams) -> Array:
        return jnp.stack(_wheel_force(torques[0], motor_reaction) + [torques[1]])

    def acceleration(
        q: Array,
        dq: Array,
        torques: Array,
        p: PhysicalParams,
        trig: tuple | None = None,
        external: Array | None = None,
    ) -> Array:
        c = pendulum_coefficients(q, dq, p, trig)
        q1, q2 = _wheel_force(torques[0], motor_reaction)
        r1, r2 = _axle_friction(dq, p)
        r3 = -product(p.b_p, dq[2])
        # Q + Q_f − H − G
        f1, f2, f3 = q1 + r1 - c.h1 - c.g1, q2 + r2 - c.h2, torques[1] + r3 - c.h3 - c.g3
        f1, f2, f3 = add_forces((f1, f2, f3), (0.0, -c.g2, 0.0), external)
        return jnp.stack(symmetric_solve_3x3(c.m11, c.m12, c.m13, c.m22, c.m23, c.m33, f1, f2, f3))

    return Model(
        name="pendulum",
        n_dof=3,
        n_inputs=2,
        dynamics_terms=pendulum_terms,
        generalized_force=generalized_force,
        acceleration=acceleration,
        trig=pendulum_trig,
        kinetic_energy=pendulum_kinetic_energy,
        potential_energy=pendulum_potential_energy,
        motor_reaction=motor_reaction,
        friction_force=pendulum_friction,
        positions=pendulum_positions,
        bodies=PENDULUM_BODIES,
    )
