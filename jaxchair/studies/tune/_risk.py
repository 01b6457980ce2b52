"""Risk measures: a batch's per-scenario costs (n,) -> one number. Pure, differentiable.

`mean_risk`, `cvar_risk` and `softmax_risk`, by name in `RISKS`; `parse_risk` reads the
command line's and `job.json`'s spelling (`mean`, `cvar[:ALPHA]`, `softmax[:T]`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from jaxchair._validate import number


def mean_risk() -> Callable[[Array], Array]:
    """The expected cost: the batch mean."""

    def mean(costs: Array) -> Array:
        return jnp.mean(costs)

    mean.__name__ = "mean"
    return mean


def cvar_risk(alpha: float = 0.8) -> Callable[[Array], Array]:
    """CVaR_α: the mean of the worst (1 − α) fraction of the batch (at least one scenario)."""
    if not 0.0 <= alpha < 1.0:
        raise ValueError(f"cvar_risk: alpha must be in [0, 1), got {alpha!r}")

    def cvar(costs: Array) -> Array:
        k = max(1, math.ceil((1.0 - alpha) * costs.shape[0]))
        return jnp.mean(jax.lax.top_k(costs, k)[0])

    cvar.__name__ = f"cvar{alpha:g}"
    return cvar


def softmax_risk(temperature: float = 1.0) -> Callable[[Array], Array]:
    """A smooth worst case: `temperature · log mean exp(cost / temperature)` (→ max as T → 0)."""
    if not temperature > 0:
        raise ValueError(f"softmax_risk: temperature must be > 0, got {temperature!r}")

    def softmax(costs: Array) -> Array:
        n = costs.shape[0]
        return temperature * (jax.nn.logsumexp(costs / temperature) - jnp.log(n))

    softmax.__name__ = f"softmax{temperature:g}"
    return softmax


RISKS: dict[str, Callable[..., Callable[[Array], Array]]] = {
    "mean": mean_risk,
    "cvar": cvar_risk,
    "softmax": softmax_risk,
}


def parse_risk(text: str) -> Callable[[Any], Any]:
    """`mean`, `cvar[:ALPHA]` or `softmax[:TEMPERATURE]` -> the risk measure."""
    name, _, arg = text.partition(":")
    if name not in RISKS:
        raise ValueError(f"risk: unknown {name!r}; choose mean, cvar[:ALPHA] or softmax[:T]")
    if name == "mean":
        if arg:
            raise ValueError(f"risk: 'mean' takes no argument, got {text!r}")
        return RISKS[name]()
    if not arg:
        return RISKS[name]()
    try:
        value = number("risk", float(arg))
    except ValueError:
        raise ValueError(f"risk: {name} needs a finite number after ':', got {text!r}") from None
    return RISKS[name](value)
