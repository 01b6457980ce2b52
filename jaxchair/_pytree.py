"""Frozen dataclasses registered as JAX pytrees.

Every concept in jaxchair (parameters, gains, states, metrics) is one of these, so that any
field can be traced, vmapped or differentiated. Unflattening bypasses `__init__` on purpose:
JAX rebuilds pytrees with tracers, batched arrays and sentinels (e.g. `in_axes` specs), and
validation belongs to construction by a user, not to JAX's bookkeeping.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, TypeVar

import jax
import numpy as np

T = TypeVar("T")


def pytree_dataclass(cls: type[T]) -> type[T]:
    """Make `cls` a frozen dataclass whose fields are all pytree leaves (children)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = tuple(f.name for f in dataclasses.fields(cls))

    def flatten_with_keys(obj):
        return [(jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in names], None

    def unflatten(_aux, children):
        obj = object.__new__(cls)
        for n, c in zip(names, children, strict=True):
            object.__setattr__(obj, n, c)
        return obj

    jax.tree_util.register_pytree_with_keys(
        cls,
        flatten_with_keys,
        unflatten,
        flatten_func=lambda o: ([getattr(o, n) for n in names], None),
    )
    return cls


def is_concrete(value: Any) -> bool:
    """True when `value` holds numbers we can inspect now (not a tracer inside jit/vmap/grad)."""
    return not isinstance(value, jax.core.Tracer)


RULE_TESTS: dict[str, Callable[[Any, Any], Any]] = {
    "finite": lambda xp, x: xp.isfinite(x),
    "positive": lambda xp, x: xp.isfinite(x) & (x > 0),
    "nonnegative": lambda xp, x: xp.isfinite(x) & (x >= 0),
    "angle": lambda xp, x: xp.isfinite(x) & (xp.abs(x) < math.pi / 2),
    "limit": lambda xp, x: ~xp.isnan(x) & (x >= 0),
}
"""What each validation rule accepts, elementwise, as `test(xp, x)` with `xp` NumPy (the
eager refusals, `check_values`) or `jax.numpy` (the traced flag, `jaxchair.sim.input_validity`):
one definition for both. `"limit"`: a number >= 0 that may be +inf (a torque limit)."""


def check_fields(obj: Any, rules: dict[str, str]) -> None:
    """Validate the concrete numeric fields of a pytree dataclass.

    Arguments:
    - `obj`: the dataclass instance.
    - `rules`: field name -> one of `"positive"`, `"nonnegative"`, `"finite"`,
      `"angle"` (finite and |x| < π/2), `"limit"` (>= 0, +inf allowed): `RULE_TESTS`.

    All fields must be real numbers, finite but for a `"limit"`; every non-scalar field must share one batch
    shape (so that a batch of parameters can be vmapped). Raises `ValueError` naming the
    offending field.
    """
    check_values(type(obj).__name__, {name: getattr(obj, name) for name in rules}, rules)


def check_values(owner: str, values: dict[str, Any], rules: dict[str, str]) -> None:
    """`check_fields` for plain values, e.g. a function's arguments (`owner`: its name)."""
    cls = owner
    batch_shape: tuple[int, ...] | None = None
    batch_field = ""
    for name, rule in rules.items():
        value = values[name]
        if not is_concrete(value):
            continue
        try:
            arr = np.asarray(value)
        except Exception as exc:  # noqa: BLE001 - anything unconvertible is a bad value
            raise ValueError(f"{cls}.{name}: not a number ({value!r})") from exc
        if arr.dtype.kind not in "iuf":  # booleans are not numbers
            raise ValueError(f"{cls}.{name}: must be a real number, got {value!r}")
        if arr.ndim > 1:
            raise ValueError(
                f"{cls}.{name}: must be a scalar or a 1-D batch, got shape {arr.shape}"
            )
        if arr.ndim == 1:
            if arr.size == 0:
                raise ValueError(f"{cls}.{name}: an empty batch")
            if batch_shape is None:
                batch_shape, batch_field = arr.shape, name
            elif arr.shape != batch_shape:
                raise ValueError(
                    f"{cls}.{name}: shape {arr.shape} does not match "
                    f"{batch_field}'s batch shape {batch_shape}"
                )
        if np.all(RULE_TESTS[rule](np, arr)):
            continue
        if rule != "limit" and not np.all(np.isfinite(arr)):
            raise ValueError(f"{cls}.{name}: must be finite, got {value!r}")
        raise ValueError(f"{cls}.{name}: {_RULE_WORDS[rule]}, got {value!r}")


_RULE_WORDS = {
    "finite": "must be finite",
    "positive": "must be > 0",
    "nonnegative": "must be >= 0",
    "angle": "must be an angle in (-pi/2, pi/2) rad",
    "limit": "must be >= 0 (inf: no limit)",
}


def as_dict(obj: Any) -> dict[str, Any]:
    """Fields of a pytree dataclass as a plain dict (values untouched)."""
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
