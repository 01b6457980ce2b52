"""`sincos` against NumPy's sin and cos (an independent implementation), and its derivative."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxchair._xla.sincos import sincos

# Absolute error bounds: one float64 ulp at 1 is 2.2e-16, one float32 ulp 1.2e-7.
TOL = {"float64": 2.3e-16, "float32": 1.2e-7}


def _angles(dtype: str) -> np.ndarray:
    rng = np.random.default_rng(0)
    dense = np.linspace(-20.0, 20.0, 400_001)  # every quadrant, many times over
    wide = rng.uniform(-1e6, 1e6, 50_000)
    # Multiples of π/4 and π/2 and their neighbours: the reduction's and the swap's edges.
    k = np.arange(-64, 65)
    edges = np.concatenate([k * np.pi / 4, k * np.pi / 2])
    edges = np.concatenate([edges, np.nextafter(edges, np.inf), np.nextafter(edges, -np.inf)])
    return np.concatenate([dense, wide, edges, [0.0, -0.0, 1e-300, -1e-300]]).astype(dtype)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_sincos_matches_numpy(dtype):
    x = _angles(dtype)
    sin, cos = jax.jit(sincos)(jnp.asarray(x))
    assert sin.dtype == cos.dtype == jnp.dtype(dtype)
    exact = x.astype(np.float64)  # NumPy's float64 values of the same (rounded) inputs
    np.testing.assert_allclose(np.asarray(sin, np.float64), np.sin(exact), rtol=0, atol=TOL[dtype])
    np.testing.assert_allclose(np.asarray(cos, np.float64), np.cos(exact), rtol=0, atol=TOL[dtype])


def test_sincos_small_angles_relative():
    """Near 0, sin x ≈ x must be accurate relative to x, not only absolutely."""
    x = np.logspace(-300, -1, 2000)
    sin, _ = sincos(jnp.asarray(np.concatenate([x, -x])))
    np.testing.assert_allclose(np.asarray(sin), np.sin(np.concatenate([x, -x])), rtol=3e-16)


@pytest.mark.parametrize(
    "x,expected",
    [(np.nan, np.nan), (np.inf, np.nan), (-np.inf, np.nan)],
)
def test_sincos_non_finite(x, expected):
    sin, cos = sincos(jnp.asarray(x))
    assert np.isnan(sin) and np.isnan(cos)


@pytest.mark.parametrize("x", [1e12, -3e15, 1e300, -1.7e308])
def test_sincos_huge_inputs_stay_bounded(x):
    sin, cos = sincos(jnp.asarray(x))
    assert np.isfinite(sin) and np.isfinite(cos)
    assert abs(float(sin)) <= 1.0 and abs(float(cos)) <= 1.0


@pytest.mark.slow
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_sincos_derivative(dtype):
    x = jnp.asarray(np.linspace(-7.0, 7.0, 301), dtype)
    dsin = jax.vmap(jax.grad(lambda v: sincos(v)[0]))(x)
    dcos = jax.vmap(jax.grad(lambda v: sincos(v)[1]))(x)
    np.testing.assert_allclose(dsin, np.cos(np.asarray(x, np.float64)), atol=TOL[dtype])
    np.testing.assert_allclose(dcos, -np.sin(np.asarray(x, np.float64)), atol=TOL[dtype])
    # Forward mode and second derivatives too (jacfwd linearizes the models for LQR).
    second = jax.vmap(jax.jacfwd(jax.jacfwd(lambda v: sincos(v)[0])))(x)
    np.testing.assert_allclose(second, -np.sin(np.asarray(x, np.float64)), atol=2 * TOL[dtype])


@pytest.mark.parametrize("dtype", ["float16", "bfloat16"])
def test_sincos_other_dtypes_fall_back(dtype):
    x = jnp.linspace(-3.0, 3.0, 61, dtype=dtype)
    sin, cos = sincos(x)
    assert sin.dtype == jnp.dtype(dtype)
    np.testing.assert_array_equal(sin, jnp.sin(x))
    np.testing.assert_array_equal(cos, jnp.cos(x))


def test_sincos_promotes_integers():
    sin, cos = sincos(jnp.arange(4))
    assert jnp.issubdtype(sin.dtype, jnp.floating)
    np.testing.assert_allclose(sin, np.sin(np.arange(4)), atol=TOL["float64"])
