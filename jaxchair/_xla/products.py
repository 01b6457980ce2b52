"""Known-zero products: terms of a parameter that is zero for a whole batch are left out at
trace time.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def known_zero(x: Any) -> bool:
    """Whether `x` is a concrete scalar zero (a Python or NumPy number, never a tracer).

    Physical parameters reach the models as NumPy scalars unless they are traced
    (`cast_floats`), so a parameter that is zero for every scenario of a batch, such as
    Table 2's b, b_w and b_p, is visible here at trace time.
    """
    return bool(isinstance(x, (int, float, np.ndarray, np.generic)) and np.ndim(x) == 0 and x == 0)


def product(*factors: Any) -> Any:
    """`factors[0] * factors[1] * …`, left to right, or a Python 0.0 if a factor is a
    `known_zero`: the term is left out at trace time.

    XLA must keep `0 · x` (it is NaN for an infinite x), so without this Table 2's b = 0
    would still cost the pendulum model's b-terms in every RK4 stage (docs/benchmarks.md).
    A traced parameter (a swept or differentiated b) keeps every term.
    """
    if any(known_zero(f) for f in factors):
        return 0.0
    out = factors[0]
    for f in factors[1:]:
        out = out * f
    return out


def add(first: Any, *terms: Any) -> Any:
    """`first + terms[0] + …`, left to right, leaving out the terms that are `known_zero`:
    a zero slope, lean or climbing force adds nothing, not even a `+ 0` XLA must keep."""
    for term in terms:
        if not known_zero(term):
            first = first + term
    return first
