"""`sincos`: sine and cosine from exact range reductions and one odd polynomial.

XLA:CPU's own float64 `sin` and `cos` were most of a step's time; this is straight-line
arithmetic that XLA vectorizes (measurements in docs/benchmarks.md). sin x =
(−1)^k S(x − kπ) with k the nearest integer to x/π, and cos x = (−1)^(j+1) S(x − (2j+1)π/2)
with j = ⌊x/π⌋: both reductions are Cody–Waite (π/2 in three parts, so n · part is exact for
the n we meet), and S is an odd polynomial for sin on [−π/2, π/2], Chebyshev-fitted to r¹⁷
in float64 and r¹¹ in float32.

Accuracy (tested against NumPy): within 2.3e-16 of the correctly rounded value in float64
and 1.2e-7 in float32 for |x| up to 1e6; beyond ~1e9 (where a pitch angle has long since
meant a fall) the reduction loses accuracy, but the result stays in [−1, 1] for every
finite input. NaN and ±inf give NaN, as `jnp.sin` does. Other dtypes (float16, bfloat16)
use `jnp.sin` / `jnp.cos`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import Array

# sin r = r + r³ · P(r²), coefficients of P highest power first. float64: a degree-7
# Chebyshev fit (mpmath.chebyfit at 40 digits) of (sin r − r) / r³ on r² ∈ [0, (π/2)²],
# i.e. sin to r¹⁷, approximation error 1.3e-18 at π/2 (Taylor needs r²¹ for that).
_SIN_F64 = (
    2.7314368769379893e-15,
    -7.643969663988074e-13,
    1.6058977292642743e-10,
    -2.505210761669045e-08,
    2.7557319219160833e-06,
    -0.00019841269841254966,
    0.008333333333333316,
    -0.16666666666666666,
)
# float32: the same fit at degree 4 (sin to r¹¹), approximation error 1.1e-10 at π/2.
_SIN_F32 = (
    -2.408009508712208e-08,
    2.753645944364609e-06,
    -0.0001984108650700057,
    0.008333332768529359,
    -0.1666666666387985,
)
# π/2 in three parts with few significant bits each (Cephes' DP1..3 times 2).
_PIO2_F64 = (1.57079625129699707031e00, 7.54978941586159635336e-08, 5.39030285815811905290e-15)
_PIO2_F32 = (1.5703125, 4.83751296997070312e-4, 7.54978995489188216e-8)


def _horner(z: Array, coefficients: tuple[float, ...]) -> Array:
    acc = jnp.full_like(z, coefficients[0])
    for c in coefficients[1:]:
        acc = acc * z + c
    return acc


def _odd_poly(r: Array, coefficients: tuple[float, ...]) -> Array:
    """sin r for |r| ≤ π/2 (kept within [−2, 2], so that it stays bounded for any input)."""
    r = jnp.clip(r, -2.0, 2.0)
    z = r * r
    return r + r * z * _horner(z, coefficients)


def _reduce(x: Array, n: Array, pio2: tuple[float, ...]) -> Array:
    """x − n · π/2, with n an integer-valued float (exact while n · pio2[0] is)."""
    return ((x - n * pio2[0]) - n * pio2[1]) - n * pio2[2]


def _is_odd(n: Array) -> Array:
    return n - 2.0 * jnp.floor(n * 0.5) == 1.0


def _sincos_poly(x: Array) -> tuple[Array, Array]:
    coefficients, pio2 = (_SIN_F64, _PIO2_F64) if x.dtype == jnp.float64 else (_SIN_F32, _PIO2_F32)
    k = jnp.floor(x * (1 / math.pi) + 0.5)  # sin: x − kπ ∈ [−π/2, π/2]
    sin = _odd_poly(_reduce(x, 2.0 * k, pio2), coefficients)
    sin = jnp.where(_is_odd(k), -sin, sin)
    j = jnp.floor(x * (1 / math.pi))  # cos x = −sin(x − π/2) and x − (2j+1)π/2 ∈ [−π/2, π/2)
    cos = _odd_poly(_reduce(x, 2.0 * j + 1.0, pio2), coefficients)
    cos = jnp.where(_is_odd(j), cos, -cos)
    return sin, cos


@jax.custom_jvp
def _sincos(x: Array) -> tuple[Array, Array]:
    return _sincos_poly(x)


@_sincos.defjvp
def _sincos_jvp(primals: tuple[Array], tangents: tuple[Array]) -> tuple[tuple, tuple]:
    (x,), (dx,) = primals, tangents
    sin, cos = _sincos(x)
    return (sin, cos), (cos * dx, -sin * dx)  # exact derivatives, not the polynomials'


def sincos(x: Array) -> tuple[Array, Array]:
    """`(sin x, cos x)` elementwise, each from one exact range reduction and one polynomial
    (see the module docstring).

    Arguments:
    - `x`: an array of angles in radians; float64 and float32 use the polynomial path,
      other dtypes `jnp.sin` / `jnp.cos`. Integers are promoted as `jnp.sin` would.

    Differentiable: the derivative is `(cos x, −sin x)` from the same evaluation.
    """
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    if x.dtype not in (jnp.float64, jnp.float32):
        return jnp.sin(x), jnp.cos(x)
    return _sincos(x)
