"""The conventional 2-DOF wheelchair of Section 3.1, in closed form.

q = [θ_b, θ_w]; inputs [τ_w]. Eq. 2's M, H, G entries are `conventional_coefficients`;
Eq. 7's q̈ = M⁻¹ (Q − H − G) is `conventional().acceleration`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
from jax import Array

from jaxchair._xla.linalg import symmetric_solve_2x2
from jaxchair._xla.products import add, product
from jaxchair._xla.sincos import sincos
from jaxchair.physics._forces import _axle_friction, _wheel_force
from jaxchair.physics._model import Model, RigidBody
from jaxchair.physics._params import PhysicalParams
from jaxchair.physics._registry import register_model
from jaxchair.physics._world import add_forces, angle_trig, offset_trig


class ConventionalCoefficients(NamedTuple):
    """The nonzero entries of Section 3.1's M, H, G (H1 = 0), as scalars; G2 is the slope's
    (a Python 0.0 on known-flat ground, the paper's G2 = 0)."""

    m11: Array
    m12: Array
    m22: Array
    h2: Array
    g1: Array
    g2: Any = 0.0


def conventional_trig(q: Array) -> tuple[Array, Array]:
    """(sin θ_b, cos θ_b): the only transcendentals of the conventional model."""
    return sincos(q[0])


def conventional_coefficients(
    q: Array, dq: Array, p: PhysicalParams, trig: tuple | None = None
) -> ConventionalCoefficients:
    """M, H, G entries of the conventional wheelchair (Section 3.1), q = [θ_b, θ_w].

    With a slope α and a lean δ (SPEC, "Beyond the paper"; zero in the paper) the body's
    coupling to the wheels sees θ_b + δ + α, its gravity θ_b + δ, and the climb adds
    G2 = (2 m_w + m_b) g r sin α.
    """
    sin_b, cos_b = conventional_trig(q) if trig is None else trig
    sin_bd, _ = offset_trig(sin_b, cos_b, p.lean)  # the body's CoG from the vertical
    sin_bda, cos_bda = offset_trig(sin_b, cos_b, add(p.lean, p.slope))  # ... from the ground
    return ConventionalCoefficients(
        m11=p.m_b * p.l**2 + p.J_b,
        m12=p.m_b * p.r * p.l * cos_bda,
        m22=(2 * p.m_w + p.m_b) * p.r**2 + 2 * p.J_w,
        h2=-p.m_b * p.r * p.l * dq[0] ** 2 * sin_bda,
        g1=-p.m_b * p.g * p.l * sin_bd,
        g2=product(2 * p.m_w + p.m_b, p.g, p.r, angle_trig(p.slope)[0]),
    )


def conventional_terms(q: Array, dq: Array, p: PhysicalParams) -> tuple[Array, Array, Array]:
    """M, H, G of the conventional wheelchair (Section 3.1) as matrices."""
    c = conventional_coefficients(q, dq, p)
    zero = jnp.zeros_like(c.m12)
    m11, m22 = c.m11 + zero, c.m22 + zero  # constants, broadcast for stacking
    mass = jnp.stack([jnp.stack([m11, c.m12]), jnp.stack([c.m12, m22])])
    return mass, jnp.stack([zero, c.h2]), jnp.stack([c.g1, c.g2 + zero])


def conventional_positions(q: Array, p: PhysicalParams) -> dict[str, Array]:
    """World-frame CoGs (SPEC, "Beyond the paper"): the wheel centre O = r θ_w (cos α,
    sin α) on the ground, the body's O + l (sin(θ_b + δ), cos(θ_b + δ))."""
    wheel = p.r * q[1] * jnp.stack([jnp.cos(p.slope), jnp.sin(p.slope)])
    body = wheel + p.l * jnp.stack([jnp.sin(q[0] + p.lean), jnp.cos(q[0] + p.lean)])
    return {"wheel": wheel, "body": body}


CONVENTIONAL_BODIES = (
    RigidBody("wheel", "m_w", "J_w", rate=(1,), count=2),
    RigidBody("body", "m_b", "J_b", rate=(0,)),
)


def conventional_kinetic_energy(q: Array, dq: Array, p: PhysicalParams) -> Array:
    """T = 2 T_w + T_b (Section 3.1; the body's coupling term at θ_b + δ + α)."""
    dtheta_b, dtheta_w = dq[0], dq[1]
    wheel = 0.5 * p.m_w * p.r**2 * dtheta_w**2 + 0.5 * p.J_w * dtheta_w**2
    body = (
        0.5 * p.m_b * p.r**2 * dtheta_w**2
        + 0.5 * p.m_b * p.l**2 * dtheta_b**2
        + p.m_b * p.r * p.l * dtheta_w * dtheta_b * jnp.cos(add(q[0], p.lean, p.slope))
        + 0.5 * p.J_b * dtheta_b**2
    )
    return 2 * wheel + body


def conventional_potential_energy(q: Array, p: PhysicalParams) -> Array:
    """U = 2 U_w + U_b with U_b = m_b g l cos(θ_b + δ) (the seat above the axle) and, on a
    slope, every mass lifted by r θ_w sin α."""
    u = p.m_b * p.g * p.l * jnp.cos(add(q[0], p.lean))
    return u + climb_energy(q, p, 2 * p.m_w + p.m_b)


def climb_energy(q: Array, p: PhysicalParams, mass: Any) -> Any:
    """(total mass) g r θ_w sin α: the height the chair has climbed, as energy (0 flat)."""
    return product(mass, p.g, p.r, q[1], angle_trig(p.slope)[0])


def conventional_friction(dq: Array, p: PhysicalParams) -> Array:
    """Q_f of the conventional model: axle friction on θ̇_w − θ̇_b (`PhysicalParams.b_w`)."""
    # astype: with b_w = 0 the terms are Python zeros, which would not carry dq's dtype.
    return jnp.stack(_axle_friction(dq, p)).astype(dq.dtype)


@register_model("conventional")
def conventional(motor_reaction: bool = False) -> Model:
    """The conventional 2-DOF wheelchair (Section 3.1), driven by the wheel torque τ_w.

    Arguments:
    - `motor_reaction`: if true, the wheel motor's reaction torque acts on the body,
      Q = [−τ_w, τ_w]; the paper (default) neglects it, Q = [0, τ_w].
    """

    def generalized_force(torques: Array, p: PhysicalParams) -> Array:
        return jnp.stack(_wheel_force(torques[0], motor_reaction))

    def acceleration(
        q: Array,
        dq: Array,
        torques: Array,
        p: PhysicalParams,
        trig: tuple | None = None,
        external: Array | None = None,
    ) -> Array:
        c = conventional_coefficients(q, dq, p, trig)
        q1, q2 = _wheel_force(torques[0], motor_reaction)
        r1, r2 = _axle_friction(dq, p)
        f1, f2 = q1 + r1 - c.g1, q2 + r2 - c.h2  # Q + Q_f − H − G
        f1, f2 = add_forces((f1, f2), (0.0, -c.g2), external)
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
        positions=conventional_positions,
        bodies=CONVENTIONAL_BODIES,
    )
