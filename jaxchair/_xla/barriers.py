"""Fusion barriers: a value computed once behind a conditional XLA cannot see through."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import Any

import jax

_SHARED: list[Any] = []  # the predicates of the `shared_predicate` contexts being traced


@contextlib.contextmanager
def shared_predicate(pred: Any) -> Iterator[None]:
    """Trace every `fusion_barrier` inside with `pred` in place of its own predicate.

    For batched runs whose lanes each keep their own clock (early exit: the step counter,
    and so the time the barriers read, differs from lane to lane): their predicates are
    then batched, and a batched conditional is a select that XLA fuses through. `pred`,
    e.g. a scan's own counter `i >= 0`, keeps the conditionals, and the bits, of runs
    that share one clock. Only tracing reads it; nothing is kept.
    """
    _SHARED.append(pred)
    try:
        yield
    finally:
        _SHARED.pop()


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
    if _SHARED:
        pred = _SHARED[-1]
    shapes = jax.eval_shape(fn, *args)  # the never-taken branch only needs fn's output shapes

    def never(*_: Any) -> Any:
        return jax.tree_util.tree_map(lambda x: jax.numpy.zeros(x.shape, x.dtype), shapes)

    return jax.lax.cond(pred, fn, never, *args)
