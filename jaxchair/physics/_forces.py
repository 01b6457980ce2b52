"""Generalized forces shared by both models: the wheel motor and the axle friction."""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from jaxchair._xla.products import product
from jaxchair.physics._params import PhysicalParams


def _axle_friction(dq: Array, p: PhysicalParams) -> tuple[Array, Array]:
    # The axle turns at the wheels' velocity relative to the body, θ̇_w − θ̇_b: its virtual
    # work −b_w (θ̇_w − θ̇_b)(δθ_w − δθ_b) gives Q_f = b_w (θ̇_w − θ̇_b) [1, −1] on [θ_b, θ_w].
    torque = product(p.b_w, dq[1] - dq[0])
    return torque, -torque


def _wheel_force(tau_w: Array, motor_reaction: bool) -> list[Array]:
    # Without reaction (the paper): Q = [0, τ_w]. With it, the motor sits between body and
    # wheel, so the body receives −τ_w (SPEC, "motor reaction").
    body = -tau_w if motor_reaction else jnp.zeros_like(tau_w)
    return [body, tau_w]
