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

from ._config import SimConfig
from ._controllers import DEFAULT_MODEL, get_controller
from ._io import read_document
from ._params import PARAM_NAMES, PARAM_UNITS, TABLE_2
from ._realism import (
    ACTUATOR_NAMES,
    NOISE_NAMES,
    REALISM_LONG_NAMES,
    REALISM_UNITS,
    Actuators,
    Sensing,
    check_realism,
)

SCENARIO_INPUTS = ("theta_b0", "omega_d", "delta_m_b")
SCENARIO_DEFAULTS = {"theta_b0": 0.2, "omega_d": 20.0, "delta_m_b": 0.0}
REALISM_INPUTS = ACTUATOR_NAMES + NOISE_NAMES
"""Per-scenario magnitudes of the realism options: actuator limits and lag, noise stds."""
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
PRECISIONS = ("float64", "float32")


@dataclasses.dataclass(frozen=True)
class GridAxis:
    """`count` evenly spaced values from `start` to `stop` (inclusive) of input `name`."""

    name: str
    start: float
    stop: float
    count: int

    def values(self) -> np.ndarray:
        return np.linspace(self.start, self.stop, self.count)


@dataclasses.dataclass(frozen=True)
class RandomAxis:
    """Random values of input `name`: `uniform` / `lhs` on [a, b], or `normal` (mean a, std b)."""

    name: str
    distribution: str
    a: float
    b: float


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A sweep: which controllers, over which inputs, with which fixed settings.

    Arguments:
    - `controllers`: controller names; each drives its default model (hsmc: conventional,
      qsmc: pendulum). Results have a `controller` dimension.
    - `grid`: `GridAxis` tuple for a Cartesian grid design, or
    - `random` + `samples` + `seed`: `RandomAxis` tuple for a Monte Carlo design.
    - `fixed`: values of inputs that are not swept. Axis and fixed names are SPEC's:
      `theta_b0`, `omega_d`, `delta_m_b`; a physical parameter name (the plant's value,
      the controller keeps its nominal model), e.g. `l` (rider height) with `delta_m_b`,
      or the friction `b_w`, `b_p`; a realism magnitude: `tau_w_max`, `tau_p_max` (N·m),
      `motor_lag` (s), `noise_theta_b`, `noise_theta_w`, `noise_theta_p`,
      `noise_dtheta_b`, `noise_dtheta_w`, `noise_dtheta_p` (stds); a gain name (for every
      swept controller). Actuators are compiled in only if a limit or the lag is named,
      noise only if a noise std is swept or fixed nonzero.
    - `params`: nominal physical parameters (plant and controller), e.g. `{"b": 0.1}`.
    - `gains`: controller name -> gains not swept (the rest are the paper's).
    - `T`, `dt`, `control_every`, `delay_periods`, `theta_fall`, `theta_p_max`: as in
      `SimConfig`.
    - `noise_seed`: scenario i's noise key is `sensing_key(noise_seed, i)` (i the flat
      scenario index, the same for every controller).
    - `precision`: `"float64"` (default) or `"float32"`.
    - `motor_reaction`: the plant option of SPEC.
    - `chunk_size`: scenarios per compiled call; default from `memory_budget_mb`.
    """

    controllers: tuple[str, ...] = ("hsmc", "qsmc")
    grid: tuple[GridAxis, ...] = ()
    random: tuple[RandomAxis, ...] = ()
    samples: int = 0
    seed: int = 0
    fixed: dict[str, float] = dataclasses.field(default_factory=dict)
    params: dict[str, float] = dataclasses.field(default_factory=dict)
    gains: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    T: float = 20.0
    dt: float = 1e-3
    control_every: int = 1
    delay_periods: int = 0
    theta_fall: float = math.pi / 2
    theta_p_max: float = math.pi / 2
    noise_seed: int = 0
    precision: str = "float64"
    motor_reaction: bool = False
    chunk_size: int | None = None
    memory_budget_mb: float = 1024.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "controllers", tuple(self.controllers))
        object.__setattr__(self, "grid", tuple(self.grid))
        object.__setattr__(self, "random", tuple(self.random))
        _validate(self)

    # -- derived ------------------------------------------------------------------------
    @property
    def design(self) -> str:
        return "grid" if self.grid else "random"

    @property
    def axes(self) -> tuple[str, ...]:
        return tuple(a.name for a in (self.grid or self.random))

    @property
    def n_points(self) -> int:
        return int(np.prod([a.count for a in self.grid])) if self.grid else self.samples

    def _named(self, names: tuple[str, ...]) -> list[str]:
        return [n for n in names if n in self.axes or n in self.fixed]

    @property
    def has_actuators(self) -> bool:
        """Whether the rollout models actuators (a limit or the lag is swept or fixed)."""
        return bool(self._named(ACTUATOR_NAMES))

    @property
    def has_noise(self) -> bool:
        """Whether the rollout draws noise (a std is swept, or fixed nonzero)."""
        return any(n in self.axes or self.fixed.get(n, 0.0) != 0 for n in NOISE_NAMES)

    @property
    def sim_config(self) -> SimConfig:
        return SimConfig(
            T=self.T,
            dt=self.dt,
            control_every=self.control_every,
            delay_periods=self.delay_periods,
            theta_fall=self.theta_fall,
            theta_p_max=self.theta_p_max,
        )

    # -- (de)serialisation --------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["controllers"] = list(self.controllers)
        d["grid"] = [dataclasses.asdict(a) for a in self.grid]
        d["random"] = [dataclasses.asdict(a) for a in self.random]
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SweepSpec:
        d = dict(d)
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"sweep spec: unknown setting(s) {sorted(unknown)}")
        d["grid"] = tuple(GridAxis(**a) for a in d.get("grid", ()))
        d["random"] = tuple(RandomAxis(**a) for a in d.get("random", ()))
        return cls(**d)


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


def known_inputs(controllers: tuple[str, ...]) -> tuple[str, ...]:
    """Every name an axis or fixed value may take for these controllers."""
    gain_sets = [set(get_controller(c).gain_names) for c in controllers]
    common_gains = sorted(set.intersection(*gain_sets)) if gain_sets else []
    return SCENARIO_INPUTS + PARAM_NAMES + REALISM_INPUTS + tuple(common_gains)


def realism_objects(
    values: dict[str, Any], actuators: bool, noise: bool, key: Any = None
) -> tuple[Actuators | None, Sensing | None]:
    """`Actuators` / `Sensing` from sweep-style names (missing ones off), or `None` where
    the option is off. `values` may hold tracers (inside the vmapped rollout)."""
    act = None
    if actuators:
        act = Actuators(
            tau_w_max=values.get("tau_w_max", math.inf),
            tau_p_max=values.get("tau_p_max", math.inf),
            lag=values.get("motor_lag", 0.0),
        )
    sensing = None
    if noise:
        stds = {n: values.get(n, 0.0) for n in NOISE_NAMES}
        sensing = Sensing(**stds, key=0 if key is None else key)
    return act, sensing


def _validate(spec: SweepSpec) -> None:
    if not spec.controllers:
        raise ValueError("sweep spec: controllers: at least one controller is needed")
    for name in spec.controllers:
        if not isinstance(name, str):
            raise ValueError(f"sweep spec: controllers: {name!r} is not a name")
        get_controller(name)  # unknown names raise, naming the choices
        DEFAULT_MODEL[name]
    if len(set(spec.controllers)) != len(spec.controllers):
        raise ValueError(f"sweep spec: controllers: duplicate in {list(spec.controllers)}")
    if spec.grid and spec.random:
        raise ValueError("sweep spec: give grid axes or random axes, not both")
    if not spec.grid and not spec.random:
        raise ValueError("sweep spec: no axis to sweep (give grid or random axes)")
    known = known_inputs(spec.controllers)
    seen: set[str] = set()
    for axis in spec.grid + spec.random:
        where = f"axis {axis.name!r}"
        if axis.name not in known:
            all_gains = {g for c in spec.controllers for g in get_controller(c).gain_names}
            hint = (
                f" (a gain of only some of {list(spec.controllers)}; sweep those controllers separately)"
                if axis.name in all_gains
                else ""
            )
            raise ValueError(
                f"sweep spec: unknown axis {axis.name!r}{hint}; known: {', '.join(known)}"
            )
        if axis.name in seen:
            raise ValueError(f"sweep spec: axis {axis.name!r} given twice")
        seen.add(axis.name)
        if isinstance(axis, GridAxis):
            start, stop = _number(f"{where} start", axis.start), _number(f"{where} stop", axis.stop)
            if isinstance(axis.count, bool) or not isinstance(axis.count, int) or axis.count < 1:
                raise ValueError(
                    f"sweep spec: {where}: count must be an integer >= 1, got {axis.count!r}"
                )
            if stop < start:
                raise ValueError(f"sweep spec: {where}: stop {stop} < start {start}")
            if axis.count == 1 and stop != start:
                raise ValueError(f"sweep spec: {where}: count 1 needs start == stop")
        else:
            a, b = _number(f"{where} a", axis.a), _number(f"{where} b", axis.b)
            if axis.distribution not in DISTRIBUTIONS:
                raise ValueError(
                    f"sweep spec: {where}: unknown distribution {axis.distribution!r}; choose one of {DISTRIBUTIONS}"
                )
            if axis.distribution == "normal" and not b > 0:
                raise ValueError(f"sweep spec: {where}: normal std must be > 0, got {b}")
            if axis.distribution != "normal" and not b > a:
                raise ValueError(f"sweep spec: {where}: high {b} must be > low {a}")
    if {"m_b", "delta_m_b"} <= seen:
        raise ValueError("sweep spec: sweep m_b or delta_m_b, not both")
    if spec.random:
        if isinstance(spec.samples, bool) or not isinstance(spec.samples, int) or spec.samples < 1:
            raise ValueError(f"sweep spec: samples must be an integer >= 1, got {spec.samples!r}")
        if isinstance(spec.seed, bool) or not isinstance(spec.seed, int) or spec.seed < 0:
            raise ValueError(f"sweep spec: seed must be an integer >= 0, got {spec.seed!r}")
    for name, value in spec.fixed.items():
        if name not in known:
            raise ValueError(f"sweep spec: unknown fixed input {name!r}; known: {', '.join(known)}")
        if name in seen:
            raise ValueError(f"sweep spec: {name!r} is both swept and fixed")
        _number(f"sweep spec: fixed {name!r}", value)
    try:  # fixed realism magnitudes must be in range (limits, lag and stds >= 0)
        check_realism(spec.fixed)
    except ValueError as exc:
        raise ValueError(f"sweep spec: fixed: {exc}") from None
    for name in ("delay_periods", "noise_seed"):
        value = getattr(spec, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"sweep spec: {name} must be an integer >= 0, got {value!r}")
    nominal = TABLE_2.replace(
        **{k: _number(f"sweep spec: params {k!r}", v) for k, v in spec.params.items()}
    )
    for controller, values in spec.gains.items():
        if controller not in spec.controllers:
            raise ValueError(f"sweep spec: gains given for {controller!r}, which is not swept")
        get_controller(controller).make_gains(**values)
    # Fixed values must themselves be valid: a plant mass <= 0 is refused here, not mid-sweep.
    plant_fixed = {k: v for k, v in spec.fixed.items() if k in PARAM_NAMES}
    plant = nominal.replace(**plant_fixed)
    if "delta_m_b" in spec.fixed:
        plant.replace(m_b=plant.m_b + spec.fixed["delta_m_b"])
    if spec.precision not in PRECISIONS:
        raise ValueError(
            f"sweep spec: precision must be one of {PRECISIONS}, got {spec.precision!r}"
        )
    if spec.chunk_size is not None and (
        isinstance(spec.chunk_size, bool)
        or not isinstance(spec.chunk_size, int)
        or spec.chunk_size < 1
    ):
        raise ValueError(f"sweep spec: chunk_size must be an integer >= 1, got {spec.chunk_size!r}")
    if not _number("sweep spec: memory_budget_mb", spec.memory_budget_mb) > 0:
        raise ValueError("sweep spec: memory_budget_mb must be > 0")
    spec.sim_config  # noqa: B018 - validates T, dt, control_every, thresholds


def read_spec_toml(path: str | Path) -> dict[str, Any]:
    """A TOML sweep spec as the dict `SweepSpec.from_dict` takes (not yet validated).

    Layout: top-level settings (`controllers`, `T`, `dt`, `precision`, ...), a `[grid]`
    table `name = [start, stop, count]`, or a `[random]` table with `samples`, `seed` and
    `name = {distribution = "uniform", low = .., high = ..}` (normal: `mean`, `std`),
    `[fixed]`, `[params]` and `[gains.CONTROLLER]` tables. See `experiments/*.toml`.
    """
    doc = dict(read_document(path, "spec file", tomllib.loads, tomllib.TOMLDecodeError))
    grid = doc.pop("grid", {})
    random = dict(doc.pop("random", {}))
    doc["grid"] = []
    for name, value in grid.items():
        if not (isinstance(value, list) and len(value) == 3):
            raise ValueError(f"spec file: grid.{name} must be [start, stop, count], got {value!r}")
        doc["grid"].append({"name": name, "start": value[0], "stop": value[1], "count": value[2]})
    doc["samples"] = random.pop("samples", 0)
    doc["seed"] = random.pop("seed", 0)
    doc["random"] = []
    for name, value in random.items():
        if not isinstance(value, dict) or "distribution" not in value:
            raise ValueError(f"spec file: random.{name} must be a table with a distribution")
        dist = value["distribution"]
        keys = ("mean", "std") if dist == "normal" else ("low", "high")
        missing = [k for k in keys if k not in value]
        if missing:
            raise ValueError(f"spec file: random.{name} ({dist}) needs {missing}")
        doc["random"].append(
            {"name": name, "distribution": dist, "a": value[keys[0]], "b": value[keys[1]]}
        )
    if "controllers" in doc:
        doc["controllers"] = tuple(doc["controllers"])
    return doc


def load_spec_toml(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec from TOML (layout: `read_spec_toml`)."""
    return SweepSpec.from_dict(read_spec_toml(path))
