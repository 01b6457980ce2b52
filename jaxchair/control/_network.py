"""The policy's network: a small tanh MLP, an `equinox` module of dense layers.

Imported only where a network is built (`jaxchair.control.policy`), so `import jaxchair`
does not pay for equinox's import. Its own layer class, not `eqx.nn.Linear`: that one draws
random weights on construction (eager JAX draws, seconds to compile on a loaded machine),
and a network read from a file or a spec is built from given arrays, often.
`eqx.nn.MLP` takes one hidden width; this takes any.
"""

from __future__ import annotations

import functools
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array


class Dense(eqx.Module):
    """`x -> weight @ x + bias`.

    Arguments:
    - `weight`: shape (out, in).
    - `bias`: shape (out,).
    """

    weight: Any
    bias: Any

    def __call__(self, x: Array) -> Array:
        return self.weight @ x + self.bias


class PolicyNetwork(eqx.Module):
    """`x -> layers[-1](tanh(... tanh(layers[0](x))))`: tanh hidden layers, a linear output.

    Arguments:
    - `layers`: the `Dense` layers, input to output.
    """

    layers: tuple[Dense, ...]

    def __call__(self, x: Array) -> Array:
        for layer in self.layers[:-1]:
            x = jnp.tanh(layer(x))
        return self.layers[-1](x)


def init_network(key: Array, sizes: tuple[int, ...], dtype: Any) -> PolicyNetwork:
    """A network of `sizes` = (inputs, hidden..., outputs), drawn from the JAX PRNG `key`:
    equinox's default initialisation (weights and biases uniform in ±1/√fan_in), drawn in
    float32 (the same numbers with and without x64) and cast to `dtype`, with the last
    layer's weight and bias zero."""
    arrays = [np.asarray(a) for a in _draw(key, tuple(sizes))]
    return _zero_last(arrays, dtype)


def seeded_network(seed: int, sizes: tuple[int, ...], dtype: Any) -> PolicyNetwork:
    """`init_network`'s distribution drawn by NumPy's `default_rng(seed)`: no JAX
    computation (eager JAX draws compile once per shape, seconds on a loaded machine), for
    the default network every `gains_type()` holds."""
    rng = np.random.default_rng(seed)
    arrays = []
    for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
        bound = 1.0 / np.sqrt(n_in)
        arrays.append(rng.uniform(-bound, bound, (n_out, n_in)).astype(np.float32))
        arrays.append(rng.uniform(-bound, bound, (n_out,)).astype(np.float32))
    return _zero_last(arrays, dtype)


@functools.partial(jax.jit, static_argnums=1)
def _draw(key: Array, sizes: tuple[int, ...]) -> list[Array]:
    keys = jax.random.split(key, 2 * (len(sizes) - 1))
    out = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        bound = 1.0 / np.sqrt(n_in)
        for k, shape in ((keys[2 * i], (n_out, n_in)), (keys[2 * i + 1], (n_out,))):
            out.append(jax.random.uniform(k, shape, jnp.float32, -bound, bound))
    return out


def _zero_last(arrays: list[np.ndarray], dtype: Any) -> PolicyNetwork:
    """Layers from [w0, b0, w1, b1, ...], the last pair zeroed: a fresh policy is its base."""
    arrays = [a.astype(dtype) for a in arrays]
    arrays[-2:] = [np.zeros_like(a) for a in arrays[-2:]]
    return from_layers(list(zip(arrays[::2], arrays[1::2], strict=True)))


def from_layers(pairs: list[tuple[Any, Any]]) -> PolicyNetwork:
    """A network from (weight, bias) pairs, input layer first, the arrays as given (no copy,
    no cast; shapes checked by the caller)."""
    return PolicyNetwork(tuple(Dense(w, b) for w, b in pairs))
