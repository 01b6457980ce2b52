"""The continuous-time algebraic Riccati equation (CARE), in pure JAX and differentiable.

    Aᵀ P + P A − P B R⁻¹ Bᵀ P + Q = 0,   P = Pᵀ ⪰ 0,   A − B R⁻¹ Bᵀ P stable.

The primal solution is the matrix-sign-function Newton iteration on the Hamiltonian with
determinant scaling (Roberts 1971; Byers 1987), a fixed number of iterations, followed by
Newton–Kleinman steps (Kleinman 1968) that polish it to working precision. Derivatives are
not taken through those iterations: a `custom_jvp` differentiates the equation itself, whose
tangent dP solves the Lyapunov equation

    A_clᵀ dP + dP A_cl + dAᵀ P + P dA + dQ − P dG P = 0,   A_cl = A − G P,  G = B R⁻¹ Bᵀ,

so gradients are exact at the solution whatever the iteration count. The matrices here are
small (the chair has at most 6 states), so every Lyapunov equation is solved as one dense
n² × n² Kronecker system.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

SIGN_ITERATIONS = 60
"""Sign-function Newton steps; determinant scaling converges in ~10-20 on the chair's
systems, and once converged a further step leaves the iterate where it is."""

KLEINMAN_STEPS = 2
"""Newton–Kleinman refinement steps after the sign iteration (each is quadratic)."""


def _float_dtype(*arrays: Array) -> jnp.dtype:
    dtype = jnp.result_type(*arrays)
    return dtype if jnp.issubdtype(dtype, jnp.inexact) else jnp.result_type(float)


def solve_lyapunov(a: Array, c: Array) -> Array:
    """X with Aᵀ X + X A + C = 0 (continuous Lyapunov), as one Kronecker solve.

    Arguments:
    - `a`: (n, n) matrix; the solution is unique when no two eigenvalues of A sum to zero
      (in particular when A is stable).
    - `c`: (n, n) right-hand side.

    With row-major vec, vec(Aᵀ X) = (Aᵀ ⊗ I) vec X and vec(X A) = (I ⊗ Aᵀ) vec X.
    """
    n = a.shape[-1]
    eye = jnp.eye(n, dtype=a.dtype)
    operator = jnp.kron(a.T, eye) + jnp.kron(eye, a.T)
    return jnp.linalg.solve(operator, -c.reshape(n * n)).reshape(n, n)


def _symmetric(x: Array) -> Array:
    return 0.5 * (x + x.T)


def _sign_iteration(hamiltonian: Array) -> Array:
    """sign(H) by Newton's iteration Z ← (Z / c + c Z⁻¹) / 2, c = |det Z|^(1/m) (m = dim)."""
    m = hamiltonian.shape[-1]

    def newton_step(_: int, z: Array) -> Array:
        z_inv = jnp.linalg.inv(z)
        _, log_abs_det = jnp.linalg.slogdet(z)
        scale = jnp.exp(log_abs_det / m)  # determinant scaling, in logs against overflow
        return 0.5 * (z / scale + scale * z_inv)

    return jax.lax.fori_loop(0, SIGN_ITERATIONS, newton_step, hamiltonian)


def _kleinman_step(a: Array, b: Array, q: Array, r: Array, p: Array) -> Array:
    """One Newton step on the CARE: K = R⁻¹BᵀP, then (A−BK)ᵀP' + P'(A−BK) + Q + KᵀRK = 0."""
    gain = jnp.linalg.solve(r, b.T @ p)
    closed = a - b @ gain
    return _symmetric(solve_lyapunov(closed, q + gain.T @ r @ gain))


def _care_primal(a: Array, b: Array, q: Array, r: Array) -> Array:
    n = a.shape[-1]
    g = b @ jnp.linalg.solve(r, b.T)  # G = B R⁻¹ Bᵀ
    hamiltonian = jnp.block([[a, -g], [-q, -a.T]])
    w = _sign_iteration(hamiltonian)
    # The stable invariant subspace [I; P] of H is the null space of sign(H) + I:
    # [W12; W22 + I] P = −[W11 + I; W21] (2n equations, n unknown columns).
    eye = jnp.eye(n, dtype=a.dtype)
    lhs = jnp.concatenate([w[:n, n:], w[n:, n:] + eye], axis=0)
    rhs = -jnp.concatenate([w[:n, :n] + eye, w[n:, :n]], axis=0)
    # Least squares by the normal equations (an LU solve), not lstsq: lstsq is an SVD, and
    # XLA:CPU runs LAPACK's SVD on a thread pool that two host devices on two cores can
    # deadlock on (seen: sweeps of LQR hanging in dgesdd). The Kleinman steps below polish
    # whatever the squared condition number costs.
    p = _symmetric(jnp.linalg.solve(lhs.T @ lhs, lhs.T @ rhs))
    for _ in range(KLEINMAN_STEPS):
        p = _kleinman_step(a, b, q, r, p)
    return p


@jax.custom_jvp
def _care(a: Array, b: Array, q: Array, r: Array) -> Array:
    return _care_primal(a, b, q, r)


@_care.defjvp
def _care_jvp(primals: tuple, tangents: tuple) -> tuple[Array, Array]:
    a, b, q, r = primals
    da, db, dq, dr = tangents
    p = _care(a, b, q, r)
    r_inv_bt = jnp.linalg.solve(r, b.T)  # R⁻¹ Bᵀ
    closed = a - b @ (r_inv_bt @ p)
    # dG for G = B R⁻¹ Bᵀ: dB R⁻¹ Bᵀ + B R⁻¹ dBᵀ − B R⁻¹ dR R⁻¹ Bᵀ.
    dg = db @ r_inv_bt + r_inv_bt.T @ db.T - r_inv_bt.T @ dr @ r_inv_bt
    forcing = da.T @ p + p @ da + _symmetric(dq) - p @ dg @ p
    return p, _symmetric(solve_lyapunov(closed, forcing))


def solve_continuous_are(a: Array, b: Array, q: Array, r: Array) -> Array:
    """The stabilizing solution P of Aᵀ P + P A − P B R⁻¹ Bᵀ P + Q = 0.

    Same equation and argument order as `scipy.linalg.solve_continuous_are` (without its
    cross term `s` and descriptor `e`). Pure JAX: jit-, vmap- and differentiable (forward
    and reverse) in every argument, exactly at the solution (see the module docstring).
    Works in the arguments' common floating dtype.

    Arguments:
    - `a`: (n, n) state matrix.
    - `b`: (n, m) input matrix; (A, B) must be stabilizable.
    - `q`: (n, n) symmetric positive semidefinite state weight; (Q, A) detectable.
    - `r`: (m, m) symmetric positive definite input weight.

    Returns the (n, n) symmetric P. Where (A, B, Q) violate the conditions above the
    Hamiltonian has imaginary-axis eigenvalues and the result is not finite.
    """
    dtype = _float_dtype(a, b, q, r)
    a, b, q, r = (jnp.asarray(x, dtype=dtype) for x in (a, b, q, r))
    return _care(a, b, q, r)


def lqr_gain(a: Array, b: Array, q: Array, r: Array) -> tuple[Array, Array]:
    """(K, P) of the infinite-horizon LQR: u = −K x minimizes ∫ xᵀQx + uᵀRu dt.

    Arguments: as `solve_continuous_are`. K = R⁻¹ Bᵀ P has shape (m, n).
    """
    p = solve_continuous_are(a, b, q, r)
    dtype = p.dtype
    b, r = jnp.asarray(b, dtype=dtype), jnp.asarray(r, dtype=dtype)
    return jnp.linalg.solve(r, b.T @ p), p
