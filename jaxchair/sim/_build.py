"""The one scenario builder: options by name in, a run's scenario, gains and stages out.

Every entry point that turns options into a run calls `build_run`: the sweep engine (one
call per lane, inside `vmap`), `jaxchair.studies.runner.run_scenario` (and so `jaxchair
simulate`), and the tuner's scenario batches. Which realism stages a run compiles in is
decided here once, by `stages_of`, so two commands given the same options compile the
same program.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

import jax.numpy as jnp

from jaxchair._pytree import as_dict
from jaxchair.control import Controller
from jaxchair.physics import PARAM_NAMES, TABLE_2, Model, PhysicalParams
from jaxchair.sim._config import SimConfig
from jaxchair.sim._names import ACTUATOR_NAMES, NOISE_NAMES, REALISM_FIELDS
from jaxchair.sim._objects import realism_objects, sensing_key
from jaxchair.sim._realism import Realism
from jaxchair.sim._scenario import PAPER_CASES, Scenario, cast_floats, make_scenario, run_dtype

SCENARIO_INPUTS: tuple[str, ...] = ("theta_b0", "omega_d", "delta_m_b")
"""The paper's scenario inputs: initial pitch, desired wheel speed, body-mass error."""

STAGE_NAMES: tuple[str, ...] = ("noise", "delay", "saturation", "lag", "push")
"""The realism stages a run may compile in, in the order the loop meets them."""


@dataclasses.dataclass(frozen=True)
class Stages:
    """Which realism stages a run compiles in: static, they set the compiled program.

    Arguments:
    - `noise`: measurement noise on the sensor path (the scenario's `Sensing`).
    - `delay`: the measurement delay on the sensor path (`SimConfig.delay_periods` > 0).
    - `actuators`: torque saturation, then motor lag, on the actuator path (the
      scenario's `Actuators`).
    - `push`: pushes on the body (the scenario's `Push`).

    Off everywhere: the paper's loop.
    """

    noise: bool = False
    delay: bool = False
    actuators: bool = False
    push: bool = False

    @property
    def names(self) -> tuple[str, ...]:
        """The stages on, by `STAGE_NAMES` (`actuators` is "saturation" and "lag")."""
        on = {
            "noise": self.noise,
            "delay": self.delay,
            "saturation": self.actuators,
            "lag": self.actuators,
            "push": self.push,
        }
        return tuple(name for name in STAGE_NAMES if on[name])

    @classmethod
    def of_scenario(cls, scenario: Scenario, config: SimConfig) -> Stages:
        """The stages `closed_loop` compiles in for `scenario` under `config` (its default
        paths: no user-built chain)."""
        return cls(
            noise=scenario.sensing is not None,
            delay=config.delay_periods > 0,
            actuators=scenario.actuators is not None,
            push=scenario.push is not None,
        )


def stages_of(realism: Realism, config: SimConfig, varies: Iterable[str] = ()) -> Stages:
    """The one rule for which stages a run compiles in.

    An option's stage is on when `realism` sets one of its magnitudes away from the
    paper's ideal (`Realism.magnitudes`), or when the run varies one per scenario (`varies`:
    a sweep's axes, a box's ranges, the names in `build_run`'s `inputs`). So
    `--motor-lag 0` alone compiles no actuator stage, in every command; an "off" value
    that is on anyway (swept through 0) gives the paper's numbers bit for bit.

    Arguments:
    - `realism`: the options every scenario shares.
    - `config`: the run's config (its `delay_periods` sets the delay stage).
    - `varies`: the names that vary per scenario.
    """
    varies = set(varies)
    return Stages(
        noise=realism.has_noise or bool(varies & set(NOISE_NAMES)),
        delay=config.delay_periods > 0,
        actuators=realism.has_actuators or bool(varies & set(ACTUATOR_NAMES)),
        push=realism.has_push or "push_force" in varies,
    )


class BuiltRun(NamedTuple):
    """What `build_run` makes: the scenario, the gains (in the run's dtype) and the stages
    the run compiles in (`Stages.of_scenario(scenario, config)`)."""

    scenario: Scenario
    gains: Any
    stages: Stages


def build_run(
    model: Model,
    controller: Controller | None,
    inputs: Mapping[str, Any] | None = None,
    realism: Realism | None = None,
    config: SimConfig = SimConfig(),
    *,
    nominal: PhysicalParams = TABLE_2,
    gains: Any = None,
    stages: Stages | None = None,
    index: Any = 0,
    dtype: Any = None,
) -> BuiltRun:
    """One run's scenario, gains and stages from options by name (pure; vmappable).

    The contract every entry point relies on:

    - The stages are `stages` if given, else `stages_of(realism, config, inputs)`: a
      realism name in `inputs` varies, so its stage is on. Give `stages` under `vmap`
      when a batch's scenarios must share one program whatever their inputs (the sweep
      passes `stages_of(realism, config, spec.axes)`).
    - An option whose stage is off is `None` in the scenario (not compiled in); one that
      is on takes its magnitudes from `inputs`, then `realism`, then the paper's ideal.
    - The noise key of a run is `sensing_key(realism.noise_seed, index)` (a sweep's flat
      scenario index, a tuner's drawn index; 0: `simulate`'s).
    - The plant is `nominal` plus `realism.plant_deltas`, with each plant parameter named
      in `inputs` at that value (the plant's own, not a change; `m_b` plus `delta_m_b`).
    - The gains are `gains` (a gains pytree, or a table of names over the paper's;
      default the paper's), with each gain named in `inputs` at that value, cast to the
      run's dtype as `simulate` casts them.

    The tuner (`studies/tune`) calls it as the engine does: per scenario, inside `vmap`,
    with `inputs` a row of `sample_box`'s columns (its noise index taken out and passed as
    `index`), `realism` the box's fixed options and `stages` the
    `stages_of(realism, config, box ranges)` of the whole batch. A box's plant values
    are the plant's own here, where `scenarios_from_inputs` passed v − nominal as a
    change (nominal + (v − nominal) may differ from v in its last bit).

    Arguments:
    - `model`, `controller`: the plant model and the controller driving it (`None`: the
      scenario alone, and `gains` in the result is `None`).
    - `inputs`: per-scenario values by name, numbers or tracers: `theta_b0`, `omega_d`,
      `delta_m_b` (missing ones: the paper's Case 1), plant parameters (`PARAM_NAMES`),
      realism magnitudes (`REALISM_FIELDS`) and the controller's gains. Another name is
      refused.
    - `realism`: the options every scenario shares (`Realism`; default the paper's chair).
    - `config`: the run's `SimConfig` (its delay sets the delay stage).
    - `nominal`: the controller's parameters (Table 2).
    - `gains`, `stages`, `index`: see above.
    - `dtype`: float32 or float64; default JAX's default float.
    """
    inputs = dict(inputs or {})
    realism = Realism() if realism is None else realism
    gain_names = () if controller is None else controller.gain_names
    known = (*SCENARIO_INPUTS, *PARAM_NAMES, *REALISM_FIELDS, *gain_names)
    unknown = sorted(set(inputs) - set(known))
    if unknown:
        raise ValueError(f"build_run: unknown input(s) {unknown}; known: {list(known)}")
    if stages is None:
        stages = stages_of(realism, config, inputs)
    values = {**PAPER_CASES[1], **realism.magnitudes, **inputs}
    key = sensing_key(realism.noise_seed, index) if stages.noise else None
    actuators, sensing, push = realism_objects(
        values, stages.actuators, stages.noise, key, push=stages.push
    )
    dtype = run_dtype(dtype)
    scenario = make_scenario(
        model,
        theta_b0=values["theta_b0"],
        omega_d=values["omega_d"],
        delta_m_b=values["delta_m_b"],
        nominal=nominal,
        plant_deltas=dict(realism.plant_deltas) or None,
        dtype=dtype,
        actuators=actuators,
        sensing=sensing,
        push=push,
    )
    plant = {k: values[k] for k in PARAM_NAMES if k in values}
    if "m_b" in plant:  # an absolute plant mass, plus any Δm_b
        plant["m_b"] = plant["m_b"] + values["delta_m_b"]
    if plant:
        plant = {k: jnp.asarray(v, dtype) for k, v in plant.items()}
        scenario = dataclasses.replace(scenario, plant=dataclasses.replace(scenario.plant, **plant))
    if controller is None:  # the scenario alone (a tuner's batch: its gains are the search's)
        return BuiltRun(scenario, None, stages)
    return BuiltRun(scenario, cast_floats(_gains(controller, gains, inputs), dtype), stages)


def _gains(controller: Controller, gains: Any, inputs: Mapping[str, Any]) -> Any:
    """`gains` (a pytree, or names over the paper's) with the gains named in `inputs`."""
    swept = {k: inputs[k] for k in controller.gain_names if k in inputs}
    if gains is None:
        gains = controller.default_gains
    if not isinstance(gains, Mapping) and not swept:
        return gains
    base = gains if not isinstance(gains, Mapping) else controller.default_gains
    # Numbers as floats; a policy's network (a pytree of arrays) as it is.
    values = {k: float(v) if hasattr(v, "__float__") else v for k, v in as_dict(base).items()}
    if isinstance(gains, Mapping):
        values.update(gains)
    return controller.gains_type(**{**values, **swept})
