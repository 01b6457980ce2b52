"""Argument value types. Each parses one token or raises `argparse.ArgumentTypeError`, which
argparse reports as `argument --FLAG: ...` (one line, exit 2).

A flag that takes a number takes it in one of three grammars (`Grammar`), chosen by the
command, never by the flag: one VALUE; START:STOP:COUNT or VALUE where the command sweeps
(a grid axis: sweep, boundary); LOW:HIGH or VALUE where it samples a box (tune's training
scenarios). A range where the command takes one value is refused, naming the flag.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import math
import os
from collections.abc import Callable


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite: {text!r}")
    return value


def _int_at_least(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be >= {low}: {text!r}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1)


def nonnegative_int(text: str) -> int:
    return _int_at_least(text, 0)


def nonnegative_float(text: str) -> float:
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0: {text!r}")
    return value


def seed(text: str) -> int:
    from jaxchair._validate import MAX_SEED

    value = _int_at_least(text, 0)
    if value > MAX_SEED:
        raise argparse.ArgumentTypeError(f"a seed must be < 2^32: {text!r}")
    return value


def host_devices(text: str) -> int:
    # XLA makes every host device up front: 10^5 of them hang the start for minutes.
    limit = max(8, 4 * (os.cpu_count() or 1))
    value = _int_at_least(text, 1)
    if value > limit:
        raise argparse.ArgumentTypeError(f"at most {limit} (4 per core): {text!r}")
    return value


def name_value(text: str) -> tuple[str, float]:
    """`NAME=VALUE` -> `(NAME, VALUE)` (a weight, a scale: no range grammar)."""
    name, value = _split_pair(text, "NAME=VALUE")
    return name, finite_float(value)


@dataclasses.dataclass(frozen=True)
class Axis:
    """START:STOP:COUNT: a grid axis of `count` values (checked by `GridAxis`)."""

    start: float
    stop: float
    count: int

    def as_dict(self, name: str) -> dict[str, object]:
        return {"name": name, "start": self.start, "stop": self.stop, "count": self.count}


class Grammar(enum.Enum):
    """What a numeric flag takes in a command (the metavar shows it)."""

    VALUE = "VALUE"
    AXIS = "START:STOP:COUNT|VALUE"
    BOX = "LOW:HIGH|VALUE"

    @property
    def words(self) -> str:
        return {
            Grammar.VALUE: "one value",
            Grammar.AXIS: "START:STOP:COUNT or one value",
            Grammar.BOX: "LOW:HIGH or one value",
        }[self]


Value = float | Axis | tuple[float, float]
Check = Callable[[str], float]


def parse_value(
    text: str, grammar: Grammar, check: Check = finite_float, swept_elsewhere: bool = True
) -> Value:
    """One token in `grammar`; `check` parses and checks each number of it.
    `swept_elsewhere`: the flag is a grid axis in sweep and boundary (the refusal says so)."""
    parts = text.split(":")
    if len(parts) == 1:
        return check(parts[0])
    if grammar is Grammar.VALUE:
        where = " in this command" if swept_elsewhere else ""
        hint = " (START:STOP:COUNT is a grid axis of sweep and boundary)" if swept_elsewhere else ""
        raise argparse.ArgumentTypeError(f"takes one value{where}, not a range: {text!r}{hint}")
    if grammar is Grammar.AXIS and len(parts) == 3:
        try:
            count = int(parts[2])
        except ValueError:
            raise argparse.ArgumentTypeError(f"COUNT must be an integer: {text!r}") from None
        return Axis(check(parts[0]), check(parts[1]), count)
    if grammar is Grammar.BOX and len(parts) == 2:
        return check(parts[0]), check(parts[1])
    raise argparse.ArgumentTypeError(f"expected {grammar.words}, got {text!r}")


def value_type(
    grammar: Grammar, check: Check = finite_float, swept_elsewhere: bool = True
) -> Callable[[str], Value]:
    """The argparse `type` of a numeric flag in `grammar` (see `parse_value`)."""

    def parse(text: str) -> Value:
        return parse_value(text, grammar, check, swept_elsewhere)

    return parse


def pair_type(
    grammar: Grammar,
    name_of: Callable[[str], str] = str,
    check_of: Callable[[str], Check] = lambda name: finite_float,
) -> Callable[[str], tuple[str, Value]]:
    """The argparse `type` of a `NAME=...` flag: `name_of` checks (and may complete) the
    name, `check_of(name)` parses each number of the value."""
    shape = {
        Grammar.VALUE: "NAME=VALUE",
        Grammar.AXIS: "NAME=START:STOP:COUNT or NAME=VALUE",
        Grammar.BOX: "NAME=LOW:HIGH or NAME=VALUE",
    }[grammar]

    def parse(text: str) -> tuple[str, Value]:
        name, value = _split_pair(text, shape)
        name = name_of(name)
        return name, parse_value(value, grammar, check_of(name))

    return parse


def _split_pair(text: str, shape: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected {shape}, got {text!r}")
    return name.strip(), value


def param_name(name: str) -> str:
    """A physical parameter's name (Table 2's, or the frictions `b_w`, `b_p`)."""
    from jaxchair.physics import PARAM_NAMES

    if name not in PARAM_NAMES:
        raise argparse.ArgumentTypeError(
            f"unknown physical parameter {name!r}; known: {', '.join(PARAM_NAMES)}"
        )
    return name


def noise_name(name: str) -> str:
    """`theta_b` or `noise_theta_b` -> `noise_theta_b` (a `Sensing` std's name)."""
    from jaxchair.sim import NOISE_NAMES

    full = name if name.startswith("noise_") else f"noise_{name}"
    if full not in NOISE_NAMES:
        states = ", ".join(n.removeprefix("noise_") for n in NOISE_NAMES)
        raise argparse.ArgumentTypeError(f"unknown state {name!r}; known: {states}")
    return full


def push_pulse(text: str) -> tuple[float, float, float]:
    """`FORCE:START:DURATION`: one push pulse (N, s, s), checked as `Push` checks it."""
    parts = text.split(":")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(
            f"expected FORCE:START:DURATION (N, s, s), e.g. 100:1:0.2, got {text!r}"
        )
    force, start, duration = (finite_float(p) for p in parts)
    for name, value in (("START", start), ("DURATION", duration)):
        if value < 0:
            raise argparse.ArgumentTypeError(f"{name} must be >= 0, got {value:g} in {text!r}")
    return force, start, duration


def realism_check(name: str) -> Check:
    """A number for realism magnitude `name` (`tau_w_max`, `motor_lag`, `noise_theta_b`,
    ...), checked as `Actuators` and `Sensing` check it, in every command alike."""

    def check(text: str) -> float:
        from jaxchair.sim import check_realism

        value = finite_float(text)
        try:
            check_realism({name: value})
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return value

    return check
