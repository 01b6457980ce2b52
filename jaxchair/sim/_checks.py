"""The realism options' rules, in one place: what each magnitude may be, and the checks.

`REALISM_RULES` names each magnitude's rule (`jaxchair._pytree.RULE_TESTS`); the objects'
`RULES` (`Actuators`, `Sensing`, `Push`), `Realism`'s plain-data checks and
`check_realism` all read it, so a rule is written once.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jaxchair._pytree import check_values
from jaxchair._validate import number
from jaxchair.sim._names import NOISE_NAMES, OBJECT_FIELDS

REALISM_RULES: dict[str, str] = {
    "tau_w_max": "limit",
    "tau_p_max": "limit",
    "motor_lag": "nonnegative",
    **dict.fromkeys(NOISE_NAMES, "nonnegative"),
    "push_force": "finite",
    "push_start": "nonnegative",
    "push_duration": "nonnegative",
}
"""Each magnitude's rule: a limit is >= 0, NaN refused, +inf none; refused when concrete,
flagged by `input_validity` when traced. The timing rule that also needs the step is
`short_pushes`."""

_DEFAULTS = {"tau_w_max": np.inf, "tau_p_max": np.inf}  # missing: off (0, or no limit)


def object_rules(kind: str) -> dict[str, str]:
    """The rules of object `kind`'s fields ("Actuators", "Sensing", "Push"), by field."""
    return {field: REALISM_RULES[name] for field, name in OBJECT_FIELDS[kind].items()}


def realism_number(name: str, value: Any) -> float | tuple[float, ...]:
    """A `Realism` magnitude as plain data, checked by its rule: a number (a push field:
    or a list of numbers, one per pulse, as a tuple); a limit may be +inf."""
    rule = REALISM_RULES[name]
    low = None if rule == "finite" else 0.0
    if isinstance(value, (list, tuple)) and name in OBJECT_FIELDS["Push"].values():
        if not value:
            raise ValueError(f"realism: {name}: an empty list of pulses")
        return tuple(number(f"realism: {name}[{i}]", v, low=low) for i, v in enumerate(value))
    if rule == "limit" and isinstance(value, (float, np.floating)) and value == np.inf:
        return float(np.inf)
    return number(f"realism: {name}", value, low=low)


def short_pushes(force: Any, duration: Any, dt: float) -> Any:
    """Which pulses are nonzero but shorter than the step `dt`, elementwise (NumPy or JAX
    arrays): the pushes `check_push_timing` refuses and `input_validity` flags."""
    return (force != 0) & (duration < dt)


def check_push_timing(values: dict[str, Any], dt: float) -> None:
    """Refuse a nonzero pulse shorter than the step `dt`: RK4 samples the force at its
    stage instants only (start, midpoint, end), so a shorter pulse could be missed whole.
    `values` holds `push_force`, `push_duration` (numbers or arrays; missing: no push)."""
    force = np.asarray(values.get("push_force", 0.0), dtype=float)
    duration = np.asarray(values.get("push_duration", 0.0), dtype=float)
    short = short_pushes(force, duration, dt)
    if np.any(short):
        worst = float(np.min(np.broadcast_to(duration, short.shape)[short]))
        raise ValueError(
            f"push_duration: a push of {worst:g} s is shorter than the step dt = {dt:g} s; "
            "RK4 samples the force at its stage instants and could miss it: give a "
            "duration >= dt"
        )


def check_realism(values: dict[str, Any], dt: float | None = None) -> None:
    """Validate realism magnitudes by their names (`tau_w_max`, `motor_lag`,
    `noise_theta_b`, `push_force`, ...; missing ones are off), as `Actuators`, `Sensing`
    and `Push` would (naming their fields), without making a PRNG key (which would start
    JAX's backend before a command has configured it); with the step `dt`, also the
    pushes' timing (`check_push_timing`)."""
    for kind in ("Actuators", "Push", "Sensing"):
        fields = OBJECT_FIELDS[kind]
        given = {f: values.get(name, _DEFAULTS.get(name, 0.0)) for f, name in fields.items()}
        if kind == "Push":  # a list of pulses is one array leaf, as `Push` makes it
            given = {
                f: np.asarray(v, dtype=float) if isinstance(v, (list, tuple)) else v
                for f, v in given.items()
            }
        check_values(kind, given, object_rules(kind))
    if dt is not None:
        check_push_timing(values, dt)
