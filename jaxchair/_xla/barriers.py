"""Fusion barriers: a value computed once behind a conditional XLA cannot see through."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax


def fusion_barrier(pred: Any, fn: Callable[..., Any], *args: Any) -> Any:
    """`fn(*args)`, computed behind a conditional XLA cannot see through.

    XLA:CPU fuses a value such as a sine into every consumer and so evaluates it several
    times; a conditional is a fusion boundary, so its result is computed once and read by
    all consumers (measurements in docs/benchmarks.md). `pred` must be true and, to keep the
    conditional, unbatched and not a compile-time constant (the scan's step counter,
    `step >= 0`); `None` calls `fn` directly.
    """
    if pred is None:
        return fn(*args)
    shapes = jax.eval_shape(fn, *args)  # the never-taken branch only needs fn's output shapes

    def never(*_: Any) -> Any:
        return jax.tree_util.tree_map(lambda x: jax.numpy.zeros(x.shape, x.dtype), shapes)

    return jax.lax.cond(pred, fn, never, *args)
