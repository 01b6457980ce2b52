"""The scenario box: the distribution a tuning draws its scenarios from, and the one
function that turns its samples into scenarios.

- `ScenarioBox`: θ_b0, Δm_b, ω_d and plant-only parameters, each uniform on a range or
  fixed; its realism a `Realism` (`jaxchair.sim`), with `(low, high)` ranges for the push
  (`realism_ranges`).
- `sample_box`: a batch of input columns, drawn with an explicit `jax.random` key.
- `scenarios_from_inputs`: input columns + the box's realism -> the batch of scenarios and
  the realism stages compiled into them. It is the only place tune builds scenarios
  (`batch_sampler` draws and builds a batch, jitted; `central_objects` gives the check
  run its stages from the same code).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from jaxchair._validate import number
from jaxchair.control import Controller
from jaxchair.physics import PARAM_NAMES, TABLE_2, Model, PhysicalParams
from jaxchair.sim import (
    PUSH_NAMES,
    REALISM_FIELDS,
    Realism,
    RealismObjects,
    Scenario,
    SimConfig,
    Stages,
    build_run,
    realism_objects,
    sensing_key,
    stages_of,
)

NOISE_INDEX = "noise_index"
"""The input column `sample_box` adds when its box has noise: each scenario's key index."""


def realism_table(
    table: Mapping[str, Any],
) -> tuple[Realism, dict[str, tuple[float, float]]]:
    """A box's realism from its table of option names (`job.json`'s `box.realism`, the
    command line's flags): the numbers as a `Realism`, the push's `(low, high)` pairs
    (lists in JSON) as ranges, in the order given (`sample_box` draws them in that order).

    Arguments:
    - `table`: names of `REALISM_FIELDS` (and `noise_seed`) -> a number, or for a push
      name `(low, high)`.
    """
    if not isinstance(table, Mapping):
        raise ValueError(
            f"ScenarioBox.realism: expected a Realism or a table of option names, got "
            f"{type(table).__name__}"
        )
    known = [*REALISM_FIELDS, "noise_seed"]
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ValueError(f"ScenarioBox.realism: unknown option(s) {unknown}; known: {known}")
    ranged = {k: v for k, v in table.items() if isinstance(v, (tuple, list))}
    if set(ranged) - set(PUSH_NAMES):
        raise ValueError(
            f"ScenarioBox.realism: only the push may take a (low, high) range, not "
            f"{sorted(set(ranged) - set(PUSH_NAMES))}"
        )
    fixed = {k: v for k, v in table.items() if k not in ranged}
    return Realism(**fixed), {k: _pair(k, v) for k, v in ranged.items()}


def _pair(name: str, v: Any) -> tuple[float, float]:
    """`(low, high)` of an input: a fixed number is `(v, v)`."""
    if not isinstance(v, (tuple, list)):
        v = number(f"ScenarioBox.{name}", v)
        return v, v
    if len(v) != 2:
        raise ValueError(f"ScenarioBox.{name}: expected (low, high) or a number, got {v!r}")
    return number(f"ScenarioBox.{name} low", v[0]), number(f"ScenarioBox.{name} high", v[1])


@dataclasses.dataclass(frozen=True)
class ScenarioBox:
    """A box of scenarios, each input uniform on its `(low, high)` (or fixed at a number).

    Arguments:
    - `theta_b0`: initial pitch (rad).
    - `delta_m_b`: body-mass uncertainty (kg).
    - `omega_d`: desired wheel speed (rad/s).
    - `params`: further plant-only physical parameters, name -> `(low, high)` or number,
      e.g. `{"l": (0.25, 0.35)}` (rider height); the controller keeps its nominal model.
    - `realism`: the realism every scenario runs with, a `Realism`: torque saturation
      (`tau_w_max`, `tau_p_max`), `motor_lag`, measurement noise (`noise_theta_b` …,
      drawn afresh for every scenario of every batch, from `noise_seed`), one push pulse;
      default the paper's ideal chair; an option at its ideal value (no limit, no lag, no
      noise) is not compiled in, as in a sweep. A table of option names is read by
      `realism_table` (`{"tau_w_max": 150.0, "push_force": (0.0, 300.0)}`: a push name
      may be a range).
      The model's options are not the box's: `motor_reaction` is `get_model`'s, plant
      changes are `params`.
    - `realism_ranges`: push names (`push_force`, `push_start`, `push_duration`) ->
      `(low, high)`, drawn per scenario like the inputs above; `realism` then holds each
      range's midpoint (the box's central chair: held-out maps and the check run).
    """

    theta_b0: tuple[float, float] | float = (-0.6, 0.6)
    delta_m_b: tuple[float, float] | float = (-30.0, 40.0)
    omega_d: tuple[float, float] | float = 10.0
    params: dict[str, tuple[float, float] | float] = dataclasses.field(default_factory=dict)
    realism: Realism = dataclasses.field(default_factory=Realism)
    realism_ranges: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)

    @property
    def stages(self) -> Stages:
        """The realism stages the box's scenarios compile in (`jaxchair.sim.stages_of`: the
        options set, and the push when its force is drawn)."""
        return stages_of(self.realism, SimConfig(), self.realism_ranges)

    @property
    def has_push(self) -> bool:
        return self.stages.push

    @property
    def has_actuators(self) -> bool:
        return self.stages.actuators

    @property
    def has_noise(self) -> bool:
        return self.stages.noise

    @property
    def fixed_realism(self) -> dict[str, float]:
        """The realism magnitudes set on every scenario (the ranged ones are `ranges()`'s)."""
        return {k: v for k, v in self.realism.magnitudes.items() if k not in self.realism_ranges}

    @property
    def central_realism(self) -> dict[str, float]:
        """The realism magnitudes with each range at its midpoint (held-out maps, checks)."""
        mid = {k: 0.5 * sum(r) for k, r in self.realism_ranges.items()}
        return {**self.fixed_realism, **mid}

    def __post_init__(self) -> None:
        realism, ranges = self.realism, dict(self.realism_ranges)
        if not isinstance(realism, Realism):
            realism, more = realism_table(realism)
            clash = sorted(set(more) & set(ranges))
            if clash:
                raise ValueError(f"ScenarioBox: {clash} given in realism and realism_ranges")
            ranges = {**more, **ranges}
        self._check_realism(realism, ranges)
        ranges = {k: _pair(k, v) for k, v in ranges.items()}
        # A ranged name holds its midpoint: `realism` is the box's central chair.
        mid = {k: 0.5 * sum(r) for k, r in ranges.items()}
        object.__setattr__(self, "realism", dataclasses.replace(realism, **mid))
        object.__setattr__(self, "realism_ranges", ranges)
        unknown = sorted(set(self.params) - set(PARAM_NAMES))
        if unknown:
            raise ValueError(
                f"ScenarioBox.params: unknown parameter(s) {unknown}; known: {list(PARAM_NAMES)}"
            )
        ranges = self.ranges()
        for name, value in ranges.items():
            lo, hi = value
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise ValueError(f"ScenarioBox.{name}: need finite low <= high, got {value!r}")
        fixed = self.fixed_realism
        for corner in (0, 1):  # a ranged push, at both ends
            Realism(**fixed, **{k: ranges[k][corner] for k in self.realism_ranges})
        # The plant at the box's corners must be physical, as `sweep` and `simulate` demand:
        # every parameter rule is a lower bound, so the low corner decides (m_b: its own low
        # value, or the nominal one, plus the lowest Δm_b).
        if "m_b" in self.params and ranges["delta_m_b"] != (0.0, 0.0):
            # As in a sweep: an absolute plant mass and a mass error are two names for one
            # quantity (set delta_m_b to 0 to give m_b itself).
            raise ValueError("ScenarioBox: give an m_b range or a delta_m_b range, not both")
        low = {k: ranges[k][0] for k in self.params}
        low["m_b"] = low.get("m_b", TABLE_2.m_b) + ranges["delta_m_b"][0]
        try:
            TABLE_2.replace(**low)
            TABLE_2.replace(**{k: ranges[k][1] for k in self.params})
        except ValueError as exc:
            raise ValueError(
                f"ScenarioBox: the plant at the box's corner is not physical: {exc}"
            ) from None

    @staticmethod
    def _check_realism(realism: Realism, ranges: dict[str, Any]) -> None:
        """Refuse what a box cannot draw: ranges but the push's, several pulses, the
        model's options."""
        if set(ranges) - set(PUSH_NAMES):
            raise ValueError(
                f"ScenarioBox.realism_ranges: only the push may take a (low, high) range, "
                f"not {sorted(set(ranges) - set(PUSH_NAMES))}"
            )
        if any(isinstance(getattr(realism, n), tuple) for n in PUSH_NAMES):
            raise ValueError("ScenarioBox.realism: a box draws one push pulse, not a list")
        if realism.motor_reaction or realism.plant_deltas:
            raise ValueError(
                "ScenarioBox.realism: motor_reaction is the model's (get_model) and plant "
                "changes are the box's params"
            )

    def ranges(self) -> dict[str, tuple[float, float]]:
        """Every input as a `(low, high)` pair (a fixed value is `(v, v)`)."""
        out = {"theta_b0": _pair("theta_b0", self.theta_b0)}
        out["delta_m_b"] = _pair("delta_m_b", self.delta_m_b)
        out["omega_d"] = _pair("omega_d", self.omega_d)
        out.update({k: _pair(k, v) for k, v in self.params.items()})
        out.update({k: _pair(k, v) for k, v in self.realism_ranges.items()})
        return out

    def to_dict(self) -> dict[str, Any]:
        """The box as `job.json` records it: the inputs, `params`, and `realism` as one
        table of option names, a range as `(low, high)` (`realism_table` reads it back)."""
        table = {k: v for k, v in self.realism.to_dict().items() if k not in self.realism_ranges}
        table.update(self.realism_ranges)
        return {
            "theta_b0": self.theta_b0,
            "delta_m_b": self.delta_m_b,
            "omega_d": self.omega_d,
            "params": dict(self.params),
            "realism": table,
        }


def sample_box(key: Array, box: ScenarioBox, n: int, dtype: Any = None) -> dict[str, Array]:
    """`n` scenarios' inputs drawn uniformly from `box` (one column per input)."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    ranges = box.ranges()
    keys = jax.random.split(key, len(ranges) + 1)
    columns = {
        name: jax.random.uniform(k, (n,), dtype, lo, hi)
        for k, (name, (lo, hi)) in zip(keys[1:], ranges.items(), strict=True)
    }
    if box.has_noise:  # each scenario's noise key: sensing_key(noise_seed, index), drawn here
        columns[NOISE_INDEX] = jax.random.randint(keys[0], (n,), 0, jnp.iinfo(jnp.int32).max)
    return columns


def scenarios_from_inputs(
    model: Model,
    inputs: dict[str, Array],
    nominal: PhysicalParams = TABLE_2,
    dtype: Any = None,
    realism: Realism | Mapping[str, Any] | None = None,
) -> Scenario:
    """A batch of scenarios (leading axis) from input columns (`sample_box`'s output) and
    the box's realism (`ScenarioBox.realism`) on every scenario: tune's one scenario
    builder, which also decides the realism stages compiled in (an option whose
    magnitudes are the ideal's is left out, as a sweep leaves it out).

    Arguments:
    - `model`: the plant model.
    - `inputs`: columns of `theta_b0`, `omega_d`, `delta_m_b`, plant parameters (absolute
      values, plant only), drawn push names and `NOISE_INDEX`.
    - `nominal`: the controller's parameters; `dtype`: the float type.
    - `realism`: a `Realism` (or a table, `realism_table`); default the paper's chair.
    """
    dtype = jnp.result_type(float) if dtype is None else dtype
    if realism is None:
        realism = Realism()
    elif not isinstance(realism, Realism):
        realism = realism_table(realism)[0]
    drawn = [k for k in inputs if k != NOISE_INDEX]
    stages = stages_of(realism, SimConfig(), drawn)

    def one(values: dict[str, Array]) -> Scenario:
        row = {k: values[k] for k in drawn}
        index = values.get(NOISE_INDEX, 0)  # present where the box has noise
        run = build_run(
            model, None, row, realism, nominal=nominal, stages=stages, index=index, dtype=dtype
        )
        return run.scenario

    return jax.vmap(one)(inputs)


def central_objects(box: ScenarioBox) -> RealismObjects:
    """The realism objects of the box's central chair (`box.realism`, noise index 0): what
    the job's check run (`jaxchair simulate --gains`) runs with."""
    stages = box.stages
    key = sensing_key(box.realism.noise_seed, 0) if stages.noise else None
    return realism_objects(
        box.realism.magnitudes, stages.actuators, stages.noise, key, push=stages.push
    )


def batch_devices(controller: Controller) -> list[Any]:
    """The devices a tuning lays its batches over: the local ones, except on several CPU
    host devices for a controller with a `prepare` step (LQR's Riccati solve), which then
    runs on one.

    In a tuning `prepare`'s inputs vary per scenario (ω_d is drawn for each; CMA-ES also
    batches the gains), so its solves are batched LAPACK calls. XLA:CPU's LAPACK kernels
    split a big enough batch over the thread pool the host devices execute on and block
    until the pieces are done: with two devices on two cores both pool threads block and
    the pieces never run (a `tune` of LQR-PM on 16 validation scenarios never returned).
    The sweep engine has the same rule (`Engine.devices_of`).

    Arguments:
    - `controller`: its `prepare`.
    """
    devices = jax.local_devices()
    if len(devices) > 1 and devices[0].platform == "cpu" and controller.prepare is not None:
        return devices[:1]
    return devices


def _batch_sharding(n: int, devices: list[Any]) -> Any:
    """Split a batch of `n` scenarios over `devices` (CPU cores as host devices), or `None`
    where it does not divide evenly or there is one device."""
    if len(devices) < 2 or n % len(devices):
        return None
    mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))


def batch_sampler(
    model: Model,
    box: ScenarioBox,
    n: int,
    nominal: PhysicalParams,
    dtype: Any,
    devices: list[Any] | None = None,
) -> Callable[[Array], Scenario]:
    """`key -> n scenarios from box`, jitted, laid out over `devices` (default: the local
    ones; a search passes `batch_devices(controller)`): every computation on the batch is
    then split between them by jit's sharding propagation."""

    def draw(key: Array) -> Scenario:
        inputs = sample_box(key, box, n, dtype)
        return scenarios_from_inputs(model, inputs, nominal, dtype, box.realism)

    devices = jax.local_devices() if devices is None else list(devices)
    return jax.jit(draw, out_shardings=_batch_sharding(n, devices))
