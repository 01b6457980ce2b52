"""The world frame beyond the paper: the ground's slope, the rider's lean, and forces on
points (SPEC, "Beyond the paper").

Both angles enter the closed forms only as offsets of θ_b (θ_b + α, θ_b + δ, θ_b + δ + α),
applied to the sines and cosines the models already compute; an offset that is a known
zero (Table 2's flat ground and upright rider) is left out at trace time, so the paper's
terms stay the same expressions, bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from jaxchair._xla.products import add, known_zero


def offset_trig(sin_x: Any, cos_x: Any, angle: Any) -> tuple[Any, Any]:
    """(sin(x + angle), cos(x + angle)) from sin x and cos x by the angle-sum identities;
    the inputs themselves when `angle` is a known zero."""
    if known_zero(angle):
        return sin_x, cos_x
    sin_a, cos_a = angle_trig(angle)
    return sin_x * cos_a + cos_x * sin_a, cos_x * cos_a - sin_x * sin_a


def angle_trig(angle: Any) -> tuple[Any, Any]:
    """(sin, cos) of a parameter angle, or Python (0.0, 1.0) for a known zero (flat ground,
    an upright rider): the terms they scale are then left out or unchanged."""
    if known_zero(angle):
        return 0.0, 1.0
    return jnp.sin(angle), jnp.cos(angle)


def horizontal_force(position: Callable[[Array], Array], q: Array, force: Any) -> Array:
    """Generalized forces of a horizontal force `force` (N, + forward) on a point:
    Q_i = F ∂x/∂q_i, the point's position Jacobian by `jax.jacfwd` (virtual work)."""
    return force * jax.jacfwd(lambda q_: position(q_)[0])(q)


def add_forces(forces: tuple, extra: tuple, external: Array | None) -> tuple:
    """`forces[i] + extra[i] + external[i]`, leaving out the `extra` terms that are known
    zeros and `external` when it is `None` (the paper's terms then stay as they are)."""
    out = [add(force, term) for force, term in zip(forces, extra, strict=True)]
    if external is not None:
        out = [force + external[i] for i, force in enumerate(out)]
    return tuple(out)
