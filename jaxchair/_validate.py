"""Strict checks of user input, shared by every reader of specs, jobs, gains and flags.

One rule everywhere: a value has the type it is documented to have. Booleans are not
numbers, strings are not booleans, tables are dicts, integers must fit, and unknown keys
are refused. NumPy scalars count as the Python type they stand for. Every check raises
`ValueError` naming where the value came from (`where`), so a caller reports it in one
line.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

MAX_INT = 2**63 - 1
"""The largest integer a setting may take (it must fit the int64 it becomes)."""
MAX_SEED = 2**32 - 1
"""Seeds are unsigned 32-bit integers: `jax.random.key` takes no more on every platform."""
MAX_DEPTH = 32
"""Deeper JSON or TOML is refused before parsing (no document of ours nests past 6)."""
MAX_DOCUMENT_BYTES = 64 * 2**20


class InputError(ValueError):
    """Bad input that shows only once a run has begun (e.g. sampled values out of range):
    still the user's input, so the command line reports it as such (exit 2)."""


def show(value: Any, limit: int = 60) -> str:
    """`repr(value)`, cut to `limit` characters (a message stays one readable line)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**limit:
        return f"an integer of {len(str(abs(value)))} digits"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 4] + " ..."


def _kind(value: Any) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, (list, tuple)):
        return "a list"
    if value is None:
        return "null"
    return type(value).__name__


def number(where: str, value: Any, *, low: float | None = None, positive: bool = False) -> float:
    """`value` as a finite float: a real number, not a boolean or a string.

    Arguments:
    - `where`: the field, for the message.
    - `value`: a Python or NumPy integer or float.
    - `low`: refuse values below it; `positive`: refuse values <= 0.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise ValueError(f"{where}: must be a number, got {_kind(value)} ({show(value)})")
    try:
        result = float(value)
    except OverflowError:
        raise ValueError(f"{where}: {show(value)} is too large") from None
    if not math.isfinite(result):
        raise ValueError(f"{where}: must be finite, got {show(value)}")
    if positive and not result > 0:
        raise ValueError(f"{where}: must be > 0, got {show(value)}")
    if low is not None and result < low:
        raise ValueError(f"{where}: must be >= {low:g}, got {show(value)}")
    return result


def integer(where: str, value: Any, *, low: int = 0, high: int = MAX_INT) -> int:
    """`value` as an int in `[low, high]`: an integer, not a boolean or a float."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{where}: must be an integer, got {_kind(value)} ({show(value)})")
    result = int(value)
    if not low <= result <= high:
        bound = f"in [{low}, {high}]" if high < MAX_INT else f">= {low}"
        raise ValueError(f"{where}: must be an integer {bound}, got {result}")
    return result


def boolean(where: str, value: Any) -> bool:
    """`value` as a bool: only `true`/`false`, never a string or a number."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{where}: must be true or false, got {_kind(value)} ({show(value)})")
    return bool(value)


def string(where: str, value: Any, choices: Iterable[str] | None = None) -> str:
    """`value` as a str, one of `choices` if given."""
    if not isinstance(value, str):
        raise ValueError(f"{where}: must be a string, got {_kind(value)} ({show(value)})")
    if choices is not None:
        choices = tuple(choices)
        if value not in choices:
            raise ValueError(f"{where}: must be one of {', '.join(choices)}; got {show(value)}")
    return value


def table(where: str, value: Any, known: Iterable[str] | None = None) -> dict[str, Any]:
    """`value` as a dict with string keys, all in `known` if given."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{where}: must be a table, got {_kind(value)} ({show(value)})")
    for key in value:
        if not isinstance(key, str):
            raise ValueError(f"{where}: keys must be names, got {show(key)}")
    if known is not None:
        known = tuple(known)
        unknown = sorted(set(value) - set(known))
        if unknown:
            raise ValueError(
                f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; known: {', '.join(known)}"
            )
    return dict(value)


def sequence(where: str, value: Any) -> list[Any]:
    """`value` as a list: a list or tuple, not a string or a table."""
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"{where}: must be a list, got {_kind(value)} ({show(value)})")
    return list(value)


def numbers(where: str, value: Any, **rule: Any) -> dict[str, float]:
    """A table of name -> number (`rule` as in `number`)."""
    return {k: number(f"{where}.{k}", v, **rule) for k, v in table(where, value).items()}


def nesting_depth(text: str, comments: bool = False) -> int:
    """The deepest nesting of `[`/`{` in JSON or TOML text, outside strings (a linear scan;
    `comments`: `#` starts a comment, as in TOML, whose `'...'` strings have no escapes)."""
    depth = deepest = 0
    quote = ""
    escaped = in_comment = False
    for ch in text:
        if in_comment:
            in_comment = ch != "\n"
        elif quote:
            if escaped:
                escaped = False
            elif ch == "\\" and quote == '"':
                escaped = True
            elif ch == quote:
                quote = ""
        elif ch == '"' or (comments and ch == "'"):
            quote = ch
        elif comments and ch == "#":
            in_comment = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def check_nesting(text: str, comments: bool = False) -> None:
    """Refuse documents larger than `MAX_DOCUMENT_BYTES` or nested past `MAX_DEPTH`."""
    if len(text) > MAX_DOCUMENT_BYTES:
        raise ValueError(f"larger than {MAX_DOCUMENT_BYTES // 2**20} MiB")
    if nesting_depth(text, comments) > MAX_DEPTH:
        raise ValueError(f"nested deeper than {MAX_DEPTH} levels")


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON (strict JSON has no NaN or Infinity)")


def loads_json(text: str) -> Any:
    """Strict JSON: no NaN/Infinity literals, no nesting deeper than `MAX_DEPTH`.

    Raises `json.JSONDecodeError` or `ValueError`, never `RecursionError`.
    """
    check_nesting(text)
    return json.loads(text, parse_constant=_no_constant)


def loads_toml(text: str) -> dict[str, Any]:
    """TOML, with `check_nesting` first (tomllib recurses into nested arrays)."""
    import tomllib

    check_nesting(text, comments=True)
    return tomllib.loads(text)


ENV_TRUE = ("1", "true", "yes", "on")
ENV_FALSE = ("", "0", "false", "no", "off")
"""How a boolean environment variable (`JAXCHAIR_DEBUG`, `JAXCHAIR_NO_CACHE`) is read, in
any case and with spaces around; unset is false."""


def env_flag(name: str, *, strict: bool = True) -> bool:
    """The boolean environment variable `name`: true for 1/true/yes/on, false for
    0/false/no/off, empty or unset.

    Arguments:
    - `name`: the variable.
    - `strict`: refuse any other value (`ValueError` naming the variable); with False it
      reads as false (for a caller already reporting an error).
    """
    text = os.environ.get(name, "").strip().lower()
    if text in ENV_TRUE:
        return True
    if text in ENV_FALSE or not strict:
        return False
    raise ValueError(
        f"environment variable {name}={show(os.environ[name])}: expected a boolean, "
        f"{'/'.join(ENV_TRUE)} or {'/'.join(v for v in ENV_FALSE if v)} (or empty)"
    )


def physical_memory_bytes() -> int | None:
    """This machine's memory (None where the OS does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


MEMORY_FRACTION = 0.75
"""A run may plan to hold at most this share of the machine's memory."""


def check_memory(what: str, needed: float) -> None:
    """Refuse, before computing, a run whose data would not fit in this machine's memory."""
    total = physical_memory_bytes()
    if total is not None and needed > MEMORY_FRACTION * total:
        raise InputError(
            f"{what} would need about {needed / 2**30:.3g} GiB of memory; this machine has "
            f"{total / 2**30:.3g} GiB"
        )
