"""Closed-form inverses and solves of the small symmetric matrices the models produce, on
scalars.

The mass matrices are 2×2 and 3×3 and symmetric. Written element by element (adjugates,
Cramer's rule) they compile to a few fused elementwise loops under `vmap`; stacked matrices
with batched LAPACK calls or matrix products do not. The controllers need M⁻¹'s entries
(`symmetric_inverse_*`); the models only M⁻¹ f (`symmetric_solve_*`).
"""

from __future__ import annotations

from jax import Array


def symmetric_inverse_2x2(m11: Array, m12: Array, m22: Array) -> tuple[Array, Array, Array]:
    """(M⁻¹11, M⁻¹12, M⁻¹22) of the symmetric matrix [[m11, m12], [m12, m22]]."""
    inv_det = 1.0 / (m11 * m22 - m12 * m12)
    return m22 * inv_det, -m12 * inv_det, m11 * inv_det


def symmetric_inverse_3x3(
    m11: Array, m12: Array, m13: Array, m22: Array, m23: Array, m33: Array
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """(M⁻¹11, M⁻¹12, M⁻¹13, M⁻¹22, M⁻¹23, M⁻¹33) of a symmetric 3×3 matrix (adjugate)."""
    c11 = m22 * m33 - m23 * m23
    c12 = m13 * m23 - m12 * m33
    c13 = m12 * m23 - m13 * m22
    inv_det = 1.0 / (m11 * c11 + m12 * c12 + m13 * c13)
    return (
        c11 * inv_det,
        c12 * inv_det,
        c13 * inv_det,
        (m11 * m33 - m13 * m13) * inv_det,
        (m12 * m13 - m11 * m23) * inv_det,
        (m11 * m22 - m12 * m12) * inv_det,
    )


def symmetric_solve_2x2(
    m11: Array, m12: Array, m22: Array, f1: Array, f2: Array
) -> tuple[Array, Array]:
    """x with [[m11, m12], [m12, m22]] x = f, by Cramer's rule.

    Each component divides by the determinant itself instead of sharing a reciprocal: XLA
    then fuses the whole solve into the one loop that writes x, where a shared 1/det (or
    inverse entries) is materialized by loops of its own (see `symmetric_solve_3x3`).
    """
    det = m11 * m22 - m12 * m12
    return (m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det


def symmetric_solve_3x3(
    m11: Array,
    m12: Array,
    m13: Array,
    m22: Array,
    m23: Array,
    m33: Array,
    f1: Array,
    f2: Array,
    f3: Array,
) -> tuple[Array, Array, Array]:
    """x with the symmetric M x = f, by Cramer's rule: x = adj(M) f / det M.

    The models' accelerations (Eq. 7) use this, not `symmetric_inverse_3x3` times f: with
    the division in each component XLA compiles an RK4 stage's q̈ to a single fused loop
    (docs/benchmarks.md).
    """
    c11 = m22 * m33 - m23 * m23
    c12 = m13 * m23 - m12 * m33
    c13 = m12 * m23 - m13 * m22
    c22 = m11 * m33 - m13 * m13
    c23 = m12 * m13 - m11 * m23
    c33 = m11 * m22 - m12 * m12
    det = m11 * c11 + m12 * c12 + m13 * c13
    return (
        (c11 * f1 + c12 * f2 + c13 * f3) / det,
        (c12 * f1 + c22 * f2 + c23 * f3) / det,
        (c13 * f1 + c23 * f2 + c33 * f3) / det,
    )
