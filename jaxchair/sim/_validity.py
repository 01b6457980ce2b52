"""Whether a run's inputs are a physical chair, computed in JAX, so it holds under `jit`,
`vmap` and `grad`.

The constructors (`PhysicalParams`, the gains, `Actuators`, `Sensing`, `Push`) refuse a bad
concrete value, naming the field. A traced value cannot be refused there: its number is not
known until the compiled run computes it. `input_validity` evaluates the same rules (each
class's `RULES`, tested by `jaxchair._pytree.RULE_TESTS`) on the values themselves, and the
run's metrics carry the answer as `invalid_input`, which voids every verdict
(`jaxchair.sim._metrics.void_invalid`). Why a flag and not a raised error
(`jax.experimental.checkify`, `equinox.error_if`): docs/simulation-and-realism.md, "Inputs
that are not a chair, under jit and vmap".
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
from jax import Array

from jaxchair._pytree import RULE_TESTS
from jaxchair.physics import PhysicalParams, Reference
from jaxchair.sim._checks import short_pushes
from jaxchair.sim._config import SimConfig
from jaxchair.sim._objects import Actuators, Push, Sensing


def fields_hold(obj: Any, rules: dict[str, str]) -> Array:
    """Whether every element of every field of `obj` named in `rules` passes its rule: a
    scalar boolean, traceable. A field that is not a real number (a boolean, a string)
    fails, as the eager check refuses it.

    Arguments:
    - `obj`: a pytree dataclass (`PhysicalParams`, gains, `Actuators`, ...).
    - `rules`: field name -> rule name (the class's `RULES`).
    """
    ok = jnp.array(True)
    for name, rule in rules.items():
        try:
            value = jnp.asarray(getattr(obj, name))
        except TypeError:
            return jnp.array(False)
        if value.dtype.kind not in "iuf":  # booleans are not numbers
            return jnp.array(False)
        ok = ok & jnp.all(RULE_TESTS[rule](jnp, value))
    return ok


def input_validity(controller: Any, scenario: Any, gains: Any, config: SimConfig) -> Array:
    """Whether a run's inputs are a physical chair: a scalar boolean (per scenario under
    `vmap`), true where every eager refusal would have let them through.

    Checked, by the rules the constructors apply to concrete values: the plant's and the
    nominal parameters (`PhysicalParams.RULES`: positive masses and wheel radius,
    nonnegative inertias and lengths, |slope|, |lean| < π/2, all finite), the reference
    (finite), the initial state (finite), the gains (`controller.gains_type.RULES`), and
    where present the actuators (limits >= 0 or inf, lag >= 0), the sensing (noise >= 0)
    and the pushes (finite force, start and duration >= 0, and no nonzero pulse shorter
    than `config.dt`, `short_pushes`). `simulate` and the sweep engine pass its negation
    to `metrics_finalize` as `invalid`. The values are those the run computes with (cast
    to its dtype).

    Arguments:
    - `controller`: the controller (its gains' rules).
    - `scenario`: the `Scenario`.
    - `gains`: the gains the run uses (before any `prepare`).
    - `config`: the run's settings (the step `dt`).
    """
    ok = fields_hold(scenario.plant, PhysicalParams.RULES)
    ok = ok & fields_hold(scenario.nominal, PhysicalParams.RULES)
    ok = ok & fields_hold(scenario.reference, Reference.RULES)
    ok = ok & fields_hold(scenario.initial, {"q": "finite", "dq": "finite"})
    ok = ok & fields_hold(gains, getattr(controller.gains_type, "RULES", {}))
    if scenario.actuators is not None:
        ok = ok & fields_hold(scenario.actuators, Actuators.RULES)
    if scenario.sensing is not None:
        ok = ok & fields_hold(scenario.sensing, Sensing.RULES)
    push = scenario.push
    if push is not None:
        short = short_pushes(jnp.asarray(push.force), jnp.asarray(push.duration), config.dt)
        ok = ok & fields_hold(push, Push.RULES) & ~jnp.any(short)
    return ok
