"""Fusion barriers: a value computed once behind a conditional XLA cannot see through."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax


def fusion_barrier(pred: Any, fn: Callable[..., Any], *args: Any) -> Any:
    """`fn(*args)`, computed behind a conditional XLA cannot see through.

    XLA:CPU fuses a float64 sine or cosine into every consumer and so evaluates it several
    times (43 sines per QSMC step where the source has 10). A conditional is a fusion
    boundary: its result is computed once and read by all consumers. `pred` must be true
    and, to keep the conditional, unbatched and not a compile-time constant (the scan's step
    counter, `step >= 0`); `None` calls `fn` directly. Measured: 2.3x on the QSMC step.
    """
    if pred is None:
        return fn(*args)
    shapes = jax.eval_shape(fn, *args)  # the never-taken branch only needs fn's output shapes

    def never(*_: Any) -> Any:
        return jax.tree_util.tree_map(lambda x: jax.numpy.zeros(x.shape, x.dtype), shapes)

    return jax.lax.cond(pred, fn, never, *args)
