"""Closed-form inverses of the small (2×2, 3×3) matrices the models produce.

Batched LAPACK calls are slow under `vmap` on CPU for matrices this small; the adjugate
formulas are exact, differentiable and fuse with the surrounding elementwise code.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array


def inverse_2x2(m: Array) -> Array:
    """Inverse of a 2×2 matrix by its adjugate."""
    a, b, c, d = m[0, 0], m[0, 1], m[1, 0], m[1, 1]
    det = a * d - b * c
    return jnp.stack([jnp.stack([d, -b]), jnp.stack([-c, a])]) / det


def inverse_3x3(m: Array) -> Array:
    """Inverse of a 3×3 matrix by its adjugate (cofactors transposed)."""
    a, b, c = m[0, 0], m[0, 1], m[0, 2]
    d, e, f = m[1, 0], m[1, 1], m[1, 2]
    g, h, i = m[2, 0], m[2, 1], m[2, 2]
    co_a, co_b, co_c = e * i - f * h, -(d * i - f * g), d * h - e * g
    det = a * co_a + b * co_b + c * co_c
    adj = jnp.stack(
        [
            jnp.stack([co_a, -(b * i - c * h), b * f - c * e]),
            jnp.stack([co_b, a * i - c * g, -(a * f - c * d)]),
            jnp.stack([co_c, -(a * h - b * g), a * e - b * d]),
        ]
    )
    return adj / det


def small_inverse(m: Array) -> Array:
    """Inverse of a 2×2 or 3×3 matrix in closed form."""
    n = m.shape[-1]
    if m.shape != (n, n) or n not in (2, 3):
        raise ValueError(f"small_inverse: expected a 2x2 or 3x3 matrix, got shape {m.shape}")
    return inverse_2x2(m) if n == 2 else inverse_3x3(m)
