"""What a sweep computes: axes, design and fixed settings (`SweepSpec`), validated up front.

A spec is plain data: it round-trips through JSON (stored with every result) and can be
read from TOML. Every error names the offending field, before any compute starts.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from jaxchair._validate import (
    MAX_SEED,
    integer,
    loads_toml,
    number,
    numbers,
    sequence,
    show,
    string,
    table,
)
from jaxchair.control import DEFAULT_MODEL, get_controller
from jaxchair.io import gains_table, read_document
from jaxchair.physics import PARAM_NAMES, PARAM_UNITS, TABLE_2
from jaxchair.sim import (
    PAPER_CASES,
    REALISM_FIELDS,
    REALISM_LONG_NAMES,
    REALISM_UNITS,
    SCENARIO_INPUTS,
    Realism,
    SimConfig,
    Stages,
    stages_of,
)

SCENARIO_DEFAULTS = dict(PAPER_CASES[1])
"""SPEC's default scenario (the paper's Case 1), for inputs a spec neither sweeps nor fixes."""
UNITS = {
    "theta_b0": "rad",
    "omega_d": "rad/s",
    "delta_m_b": "kg",
    **PARAM_UNITS,
    **REALISM_UNITS,
}
LONG_NAMES = {
    "theta_b0": "initial pitch θ_b0",
    "omega_d": "desired wheel speed ω_d",
    "delta_m_b": "body-mass uncertainty Δm_b",
    **REALISM_LONG_NAMES,
}
DISTRIBUTIONS = ("uniform", "normal", "lhs")
MAX_POINTS = 2**31 - 1
"""The most scenarios a sweep may have: each one's flat index (its noise key) is an int32."""
MAX_POINT_VALUES = 2**19
"""The most values an explicit design (`SweepSpec.points`) may hold, over all its inputs: the
spec, points included, is stored as JSON in `run.json` (read back up to 16 MiB) and in the
dataset's attributes, at about 20 bytes a value."""
PRECISIONS = ("float64", "float32", "auto")
STOP_AT = ("fall", "overrun", "horizon")
"""When the engine retires a scenario (`SweepSpec.stop_at`)."""


@dataclasses.dataclass(frozen=True)
class GridAxis:
    """`count` evenly spaced values from `start` to `stop` (inclusive) of input `name`."""

    name: str
    start: float
    stop: float
    count: int

    def __post_init__(self) -> None:
        name = string("sweep spec: grid axis name", self.name)
        where = f"sweep spec: axis {name!r}"
        start, stop = number(f"{where} start", self.start), number(f"{where} stop", self.stop)
        count = integer(f"{where} count", self.count, low=1, high=MAX_POINTS)
        if stop < start:
            raise ValueError(f"{where}: stop {stop} < start {start}")
        if count == 1 and stop != start:
            raise ValueError(f"{where}: count 1 needs start == stop")
        for field, value in (("start", start), ("stop", stop), ("count", count)):
            object.__setattr__(self, field, value)  # NumPy scalars become plain numbers

    def values(self) -> np.ndarray:
        return np.linspace(self.start, self.stop, self.count)


@dataclasses.dataclass(frozen=True)
class RandomAxis:
    """Random values of input `name`: `uniform` / `lhs` on [a, b], or `normal` (mean a, std b)."""

    name: str
    distribution: str
    a: float
    b: float

    def __post_init__(self) -> None:
        name = string("sweep spec: random axis name", self.name)
        where = f"sweep spec: axis {name!r}"
        dist = string(f"{where} distribution", self.distribution, DISTRIBUTIONS)
        a, b = number(f"{where} a", self.a), number(f"{where} b", self.b)
        if dist == "normal" and not b > 0:
            raise ValueError(f"{where}: normal std must be > 0, got {b}")
        if dist != "normal" and not b > a:
            raise ValueError(f"{where}: high {b} must be > low {a}")
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A sweep: which controllers, over which inputs, with which fixed settings.

    Arguments:
    - `controllers`: controller names; each drives its default model (hsmc: conventional,
      qsmc: pendulum). Results have a `controller` dimension.
    - `grid`: `GridAxis` tuple for a Cartesian grid design, or
    - `random` + `samples` + `seed`: `RandomAxis` tuple for a Monte Carlo design, or
    - `points`: input name -> values, an explicit design: scenario i takes every input's
      i-th value (the Saltelli design of `jaxchair.studies.sensitivity`, a design file).
      Results have a `sample` dimension, as for a random design. At most
      `MAX_POINT_VALUES` values in all: they are stored with the spec.
    - `fixed`: values of inputs that are not swept. Axis and fixed names are SPEC's:
      `theta_b0`, `omega_d`, `delta_m_b`; a physical parameter name (the plant's value,
      the controller keeps its nominal model), e.g. `l` (rider height) with `delta_m_b`,
      or the friction `b_w`, `b_p`; a gain name (for every swept controller). An axis may
      also sweep a realism magnitude (`tau_w_max`, `motor_lag`, `noise_theta_b`, ...);
      fixed ones belong to `realism`.
    - `params`: nominal physical parameters (plant and controller), e.g. `{"b": 0.1}`.
    - `gains`: controller name -> gains not swept (the rest are the paper's); a policy's
      `network` as a table of its arrays (`jaxchair.io.gains_to_dict`).
    - `config`: how each run is integrated and judged (`SimConfig`).
    - `realism`: the options beyond the paper every scenario shares (`Realism`); scenario
      i's noise key is `sensing_key(realism.noise_seed, i)`, i the flat scenario index.
      Actuators are compiled in only if a limit or the lag is swept or set, noise only if
      a std is swept or set nonzero.
    - `precision`: `"float64"` (default), `"float32"`, or `"auto"`: float32, then float64
      for the scenarios whose float32 run did not settle (not balanced: fell, overran,
      still moving), whose verdict is near a threshold or, on a grid, differs from a
      neighbour's (`jaxchair.studies._precision`); the dataset's
      `confirmed_float64` says which.
    - `chunk_size`: scenarios per compiled call; default from `memory_budget_mb`.
    - `stop_at`: when the engine stops simulating a scenario, its verdict decided:
      `"fall"` (default) once it fell or diverged, with every metric what the full
      horizon gives (nothing changes after a fall); `"overrun"` also once the pendulum
      left its range, its verdict then not balanced and its other numbers (peaks,
      energies, whether it fell) those up to the overrun; `"horizon"`
      never, every scenario run to T (the engine before early exit, for comparison).
    """

    controllers: tuple[str, ...] = ("hsmc", "qsmc")
    grid: tuple[GridAxis, ...] = ()
    random: tuple[RandomAxis, ...] = ()
    samples: int = 0
    seed: int = 0
    points: dict[str, tuple[float, ...]] = dataclasses.field(default_factory=dict)
    fixed: dict[str, float] = dataclasses.field(default_factory=dict)
    params: dict[str, float] = dataclasses.field(default_factory=dict)
    gains: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    config: SimConfig = SimConfig()
    realism: Realism = Realism()
    precision: str = "float64"
    chunk_size: int | None = None
    memory_budget_mb: float = 1024.0
    stop_at: str = "fall"

    def __post_init__(self) -> None:
        object.__setattr__(self, "controllers", tuple(self.controllers))
        object.__setattr__(self, "grid", tuple(self.grid))
        object.__setattr__(self, "random", tuple(self.random))
        _validate(self)

    # -- derived ------------------------------------------------------------------------
    @property
    def design(self) -> str:
        return "grid" if self.grid else "points" if self.points else "random"

    @property
    def axes(self) -> tuple[str, ...]:
        if self.points:
            return tuple(self.points)
        return tuple(a.name for a in (self.grid or self.random))

    @property
    def n_points(self) -> int:
        if self.points:
            return len(next(iter(self.points.values())))
        return math.prod(a.count for a in self.grid) if self.grid else self.samples

    @property
    def stages(self) -> Stages:
        """The realism stages every scenario compiles in: `jaxchair.sim.stages_of` of the
        realism, config and axes (the rule `simulate` and the tuner use too)."""
        return stages_of(self.realism, self.config, self.axes)

    @property
    def has_actuators(self) -> bool:
        """Whether the rollout models actuators (a limit or the lag is swept or set)."""
        return self.stages.actuators

    @property
    def has_noise(self) -> bool:
        """Whether the rollout draws noise (a std is swept, or set nonzero)."""
        return self.stages.noise

    @property
    def has_push(self) -> bool:
        """Whether the rollout pushes the chair (a push force is swept, or set nonzero)."""
        return self.stages.push

    @property
    def scenario_values(self) -> dict[str, float]:
        """Every scenario's values of the inputs that are not swept: SPEC's defaults, then
        `fixed`, then the realism magnitudes."""
        return {**SCENARIO_DEFAULTS, **self.fixed, **self.realism.magnitudes}

    # -- (de)serialisation --------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["config"] = dataclasses.asdict(self.config)
        d["realism"] = self.realism.to_dict()
        d["controllers"] = list(self.controllers)
        d["grid"] = [dataclasses.asdict(a) for a in self.grid]
        d["random"] = [dataclasses.asdict(a) for a in self.random]
        d["points"] = {name: list(values) for name, values in self.points.items()}
        if not self.points:  # a grid or random spec's document (and fingerprint) as before
            del d["points"]
        if self.stop_at == "fall":  # the same numbers as the full horizon: the same document
            del d["stop_at"]
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: Any) -> SweepSpec:
        """A spec from plain data (JSON, TOML via `read_spec_toml`), checked strictly."""
        d = upgrade_layout(table("sweep spec", d))
        d = table("sweep spec", d, known=[f.name for f in dataclasses.fields(cls)])
        config = table("sweep spec: config", d.get("config", {}), known=_CONFIG_FIELDS)
        d["config"] = SimConfig(**config)
        d["realism"] = Realism.from_dict(table("sweep spec: realism", d.get("realism", {})))
        for field, kind, keys in (
            ("grid", GridAxis, GRID_KEYS),
            ("random", RandomAxis, RANDOM_KEYS),
        ):
            items = sequence(f"sweep spec: {field}", d.get(field, ()))
            d[field] = tuple(_axis(f"{field}[{i}]", kind, keys, a) for i, a in enumerate(items))
        if "controllers" in d:
            d["controllers"] = tuple(sequence("sweep spec: controllers", d["controllers"]))
        return cls(**d)


_CONFIG_FIELDS = tuple(f.name for f in dataclasses.fields(SimConfig))
_REALISM_KEYS = tuple(f.name for f in dataclasses.fields(Realism))


def upgrade_layout(d: dict[str, Any]) -> dict[str, Any]:
    """A spec document of the first, flat layout (`T`, `noise_seed`, ... at the top level,
    realism magnitudes in `fixed`; results written before 0.2) in today's: the config's
    and the realism's names move into their tables. A document of today's passes as is."""
    d = dict(d)
    config = {k: d.pop(k) for k in _CONFIG_FIELDS if k in d}
    realism = {k: d.pop(k) for k in _REALISM_KEYS if k in d}
    if isinstance(d.get("fixed"), dict):
        fixed = dict(d["fixed"])
        realism.update({k: fixed.pop(k) for k in REALISM_FIELDS if k in fixed})
        d["fixed"] = fixed
    for key, moved in (("config", config), ("realism", realism)):
        if moved:
            if key in d:
                names = ", ".join(moved)
                raise ValueError(f"sweep spec: {names} belong(s) in [{key}], given beside it")
            d[key] = moved
    return d


GRID_KEYS = ("name", "start", "stop", "count")
RANDOM_KEYS = ("name", "distribution", "a", "b")


def _axis(where: str, kind: type, keys: tuple[str, ...], value: Any) -> Any:
    """An axis from its table, which must hold exactly `keys`."""
    value = table(f"sweep spec: {where}", value, known=keys)
    missing = [k for k in keys if k not in value]
    if missing:
        raise ValueError(f"sweep spec: {where}: missing {', '.join(missing)}")
    return kind(**value)


def known_inputs(controllers: tuple[str, ...]) -> tuple[str, ...]:
    """Every name an axis or fixed value may take for these controllers."""
    gain_sets = [set(get_controller(c).gain_names) for c in controllers]
    common_gains = sorted(set.intersection(*gain_sets)) if gain_sets else []
    return SCENARIO_INPUTS + PARAM_NAMES + REALISM_FIELDS + tuple(common_gains)


def _normalise(spec: SweepSpec) -> None:
    """Check every field's type, and store plain Python values (hashable, JSON-exact)."""

    def put(name: str, value: Any) -> None:
        object.__setattr__(spec, name, value)

    put("controllers", tuple(string("sweep spec: controllers", c) for c in spec.controllers))
    for field, kind in (("grid", GridAxis), ("random", RandomAxis)):
        for i, axis in enumerate(getattr(spec, field)):
            if not isinstance(axis, kind):
                raise ValueError(
                    f"sweep spec: {field}[{i}]: expected a {kind.__name__}, got {axis!r}"
                )
    put("samples", integer("sweep spec: samples", spec.samples))
    put("points", _points(spec.points))
    put("seed", integer("sweep spec: seed", spec.seed, high=MAX_SEED))
    for name, kind in (("config", SimConfig), ("realism", Realism)):
        if not isinstance(getattr(spec, name), kind):
            raise ValueError(
                f"sweep spec: {name}: expected a {kind.__name__}, got {show(getattr(spec, name))}"
            )
    put(
        "memory_budget_mb",
        number("sweep spec: memory_budget_mb", spec.memory_budget_mb, positive=True),
    )
    put("fixed", numbers("sweep spec: fixed", spec.fixed))
    put("params", numbers("sweep spec: params", spec.params))
    put(
        "gains",
        {
            c: gains_table(f"sweep spec: gains.{c}", g)
            for c, g in table("sweep spec: gains", spec.gains).items()
        },
    )
    put("precision", string("sweep spec: precision", spec.precision, PRECISIONS))
    put("stop_at", string("sweep spec: stop_at", spec.stop_at, STOP_AT))
    if spec.chunk_size is not None:
        put("chunk_size", integer("sweep spec: chunk_size", spec.chunk_size, low=1))


def _points(value: Any) -> dict[str, tuple[float, ...]]:
    """An explicit design's table of name -> finite numbers, all of one length (NumPy arrays
    are taken as lists)."""
    points = table("sweep spec: points", value)
    total = 0
    out = {}
    for name, values in points.items():
        where = f"sweep spec: points.{name}"
        if not (isinstance(values, np.ndarray) and values.ndim == 1):
            values = sequence(where, values)  # (another array is refused here)
        total += len(values)  # counted before an array is copied into a list
        if total > MAX_POINT_VALUES:
            raise ValueError(
                f"sweep spec: points: more than {MAX_POINT_VALUES} values in all; an explicit "
                "design is stored with the spec (use a grid or random design for more)"
            )
        if isinstance(values, np.ndarray):
            values = values.tolist()
        out[name] = tuple(number(f"{where}[{i}]", v) for i, v in enumerate(values))
    lengths = {len(v) for v in out.values()}
    if len(lengths) > 1:
        raise ValueError(f"sweep spec: points: every input needs as many values, got {lengths}")
    if 0 in lengths:
        raise ValueError("sweep spec: points: at least one value per input is needed")
    return out


def _validate(spec: SweepSpec) -> None:
    _normalise(spec)
    if not spec.controllers:
        raise ValueError("sweep spec: controllers: at least one controller is needed")
    for name in spec.controllers:
        get_controller(name)  # unknown names raise, naming the choices
        DEFAULT_MODEL[name]
    if len(set(spec.controllers)) != len(spec.controllers):
        raise ValueError(f"sweep spec: controllers: duplicate in {list(spec.controllers)}")
    if spec.grid and spec.random:
        raise ValueError("sweep spec: give grid axes or random axes, not both")
    if spec.points and (spec.grid or spec.random):
        raise ValueError("sweep spec: give points or axes (grid, random), not both")
    if not spec.grid and not spec.random and not spec.points:
        raise ValueError("sweep spec: no axis to sweep (give grid or random axes)")
    known = known_inputs(spec.controllers)
    seen: set[str] = set()
    for name in spec.axes:  # one design's: the others are empty
        if name not in known:
            all_gains = {g for c in spec.controllers for g in get_controller(c).gain_names}
            hint = (
                f" (a gain of only some of {list(spec.controllers)}; sweep those controllers separately)"
                if name in all_gains
                else ""
            )
            raise ValueError(f"sweep spec: unknown axis {name!r}{hint}; known: {', '.join(known)}")
        if name in seen:
            raise ValueError(f"sweep spec: axis {name!r} given twice")
        seen.add(name)
    if {"m_b", "delta_m_b"} <= seen:
        raise ValueError("sweep spec: sweep m_b or delta_m_b, not both")
    if spec.grid:
        n = math.prod(a.count for a in spec.grid)  # Python ints: no overflow
        if n > MAX_POINTS:
            counts = " x ".join(str(a.count) for a in spec.grid)
            raise ValueError(
                f"sweep spec: the grid has {counts} = {n:.3g} points; at most {MAX_POINTS:.3g}"
            )
        if spec.samples or spec.seed:
            raise ValueError("sweep spec: samples and seed belong to a random design, not a grid")
    elif spec.points:
        if spec.samples or spec.seed:
            raise ValueError(
                "sweep spec: samples and seed belong to a random design, not explicit points"
            )
    elif not 1 <= spec.samples <= MAX_POINTS:
        raise ValueError(
            f"sweep spec: samples must be an integer in [1, {MAX_POINTS}], got {spec.samples}"
        )
    for name in spec.fixed:
        if name in REALISM_FIELDS:
            raise ValueError(
                f"sweep spec: fixed: {name!r} is a realism option: give it as "
                f"realism=Realism({name}=...) ([realism] in a file)"
            )
        if name not in known:
            raise ValueError(f"sweep spec: unknown fixed input {name!r}; known: {', '.join(known)}")
        if name in seen:
            raise ValueError(f"sweep spec: {name!r} is both swept and fixed")
    for name in spec.realism.magnitudes:
        if name in seen:
            raise ValueError(f"sweep spec: {name!r} is both swept and set in realism")
    for name in spec.realism.plant_deltas:
        if name in seen or name in spec.fixed:
            raise ValueError(
                f"sweep spec: the plant's {name!r} is set (axis or fixed) and changed by "
                "realism.plant_deltas: give one of the two"
            )
    nominal = TABLE_2.replace(**spec.params)
    for controller, values in spec.gains.items():
        if controller not in spec.controllers:
            raise ValueError(f"sweep spec: gains given for {controller!r}, which is not swept")
        get_controller(controller).make_gains(**values)
    # Fixed values must themselves be valid: a plant mass <= 0 is refused here, not mid-sweep.
    plant_fixed = {k: v for k, v in spec.fixed.items() if k in PARAM_NAMES}
    plant = nominal.replace(**plant_fixed)
    if "delta_m_b" in spec.fixed:
        plant.replace(m_b=plant.m_b + spec.fixed["delta_m_b"])


def read_spec_toml(path: str | Path) -> dict[str, Any]:
    """A TOML sweep spec as the dict `SweepSpec.from_dict` takes (types checked there).

    Layout: top-level settings (`controllers`, `precision`, ...), a `[grid]` table
    `name = [start, stop, count]`, or a `[random]` table with `samples`, `seed` and
    `name = {distribution = "uniform", low = .., high = ..}` (normal: `mean`, `std`),
    `[fixed]`, `[params]`, `[config]` (`SimConfig`'s fields), `[realism]` (`Realism`'s)
    and `[gains.CONTROLLER]` tables. See `experiments/*.toml`.
    `samples` and `seed` may also stand at the top level, but not in both places.
    """
    doc = dict(read_document(path, "spec file", loads_toml, tomllib.TOMLDecodeError))
    try:
        return _toml_layout(doc)
    except ValueError as exc:
        raise ValueError(f"spec file {str(path)!r}: {exc}") from None


def _toml_layout(doc: dict[str, Any]) -> dict[str, Any]:
    grid = table("grid", doc.pop("grid", {}))
    random = table("random", doc.pop("random", {}))
    for key in ("grid", "random"):
        if key in doc:
            raise ValueError(f"{key} is a table of axes")
    doc["grid"] = []
    for name, value in grid.items():
        if not (isinstance(value, list) and len(value) == 3):
            raise ValueError(f"grid.{name} must be [start, stop, count], got {value!r}")
        doc["grid"].append({"name": name, "start": value[0], "stop": value[1], "count": value[2]})
    for key in ("samples", "seed"):
        if key in random:
            if key in doc:
                raise ValueError(f"{key} is given both at the top level and in [random]")
            doc[key] = random.pop(key)
    doc["random"] = []
    for name, value in random.items():
        value = table(f"random.{name}", value)
        dist = string(f"random.{name}.distribution", value.get("distribution"), DISTRIBUTIONS)
        keys = ("mean", "std") if dist == "normal" else ("low", "high")
        table(f"random.{name}", value, known=("distribution", *keys))
        missing = [k for k in keys if k not in value]
        if missing:
            raise ValueError(f"random.{name} ({dist}) needs {', '.join(missing)}")
        doc["random"].append(
            {"name": name, "distribution": dist, "a": value[keys[0]], "b": value[keys[1]]}
        )
    return doc


def load_spec_toml(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec from TOML (layout: `read_spec_toml`)."""
    return SweepSpec.from_dict(read_spec_toml(path))
