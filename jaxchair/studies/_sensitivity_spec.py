"""What a sensitivity analysis computes (`SensitivitySpec`), validated on construction.

The spec of `jaxchair.studies.sensitivity`: the ranged inputs, Saltelli's design over them
(SALib) and the sweep settings its runs share; apart from the analysis so each reads on its
own.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from jaxchair._validate import (
    MAX_SEED,
    boolean,
    integer,
    number,
    sequence,
    show,
    string,
    table,
)
from jaxchair.sim import METRIC_NAMES
from jaxchair.studies.spec import MAX_POINT_VALUES, SweepSpec, known_inputs
from jaxchair.studies.sweep import sample_points, validate_points

DEFAULT_OUTPUTS = ("balanced", "max_abs_theta_b", "energy_w", "peak_abs_power_w")
CONDITIONS = ("balanced", "tracking")
MIN_SAMPLES = 8
"""The smallest base sample N: the bootstrap resamples N blocks, and below 8 its intervals
(and Sobol' balance) mean little."""


@dataclasses.dataclass(frozen=True)
class Range:
    """Input `name` drawn uniformly from `[low, high]` (`low < high`)."""

    name: str
    low: float
    high: float

    def __post_init__(self) -> None:
        name = string("sensitivity: range name", self.name)
        where = f"sensitivity: range {name!r}"
        low, high = number(f"{where} low", self.low), number(f"{where} high", self.high)
        if not low < high:
            raise ValueError(f"{where}: LOW must be < HIGH, got {low:g}:{high:g}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)


_DESIGN_FIELDS = ("grid", "random", "samples", "seed", "points")


@dataclasses.dataclass(frozen=True)
class SensitivitySpec:
    """What a sensitivity analysis computes, validated on construction.

    Arguments:
    - `ranges`: the uncertain inputs (`Range`s, or a mapping name -> (low, high)), any name
      a sweep axis takes: scenario input, plant parameter (plant only), realism magnitude,
      gain shared by the controllers. At least one.
    - `samples`: the base sample count N, a power of 2 (Sobol' balance), at least
      `MIN_SAMPLES`: N(D + 2) runs per controller, N(2D + 2) with `second_order`.
    - `seed`: the scrambling seed of the Sobol' sequence (and, plus one, of the bootstrap).
    - `outputs`: metric names (`METRIC_NAMES`); booleans count as 0/1.
    - `condition`: None, `"balanced"`: indices among balanced runs only, or `"tracking"`:
      among runs that also hold the commanded speed (SPEC).
    - `second_order`: also the second-order indices S2 (doubles the runs).
    - `num_resamples`, `conf_level`: the bootstrap of the confidence intervals.
    - `settings`: every other `SweepSpec` field (`controllers`, `fixed`, `params`, `gains`,
      `config`, `realism`, `precision`, `chunk_size`, `memory_budget_mb`); not its design.
    """

    ranges: tuple[Range, ...]
    samples: int = 256
    seed: int = 0
    outputs: tuple[str, ...] = DEFAULT_OUTPUTS
    condition: str | None = None
    second_order: bool = False
    num_resamples: int = 100
    conf_level: float = 0.95
    settings: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "ranges", _ranges(self.ranges))
        samples = integer("sensitivity: samples", self.samples)
        if samples < MIN_SAMPLES or samples & (samples - 1):
            raise ValueError(
                f"sensitivity: samples must be a power of 2 and at least {MIN_SAMPLES} (the "
                f"base sample N of Saltelli's design, e.g. 256 or 1024), got {samples}"
            )
        put(self, "samples", samples)
        put(self, "seed", integer("sensitivity: seed", self.seed, high=MAX_SEED - 1))
        put(self, "outputs", _outputs(self.outputs))
        if self.condition is not None:
            string("sensitivity: condition", self.condition, CONDITIONS)
        put(self, "second_order", boolean("sensitivity: second_order", self.second_order))
        put(self, "num_resamples", integer("sensitivity: num_resamples", self.num_resamples, low=2))
        _check_design_size(self)
        level = number("sensitivity: conf_level", self.conf_level)
        if not 0 < level < 1:
            raise ValueError(f"sensitivity: conf_level must be in (0, 1), got {level:g}")
        put(self, "conf_level", level)
        put(self, "settings", _settings(self.settings, self.ranges))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.ranges)

    @property
    def block(self) -> int:
        """Runs per base sample: A, the D cross-samples AB_i (and BA_i), B."""
        d = len(self.ranges)
        return 2 * d + 2 if self.second_order else d + 2

    @property
    def n_runs(self) -> int:
        """Runs per controller."""
        return self.samples * self.block

    def problem(self) -> dict[str, Any]:
        """SALib's problem definition."""
        return {
            "num_vars": len(self.ranges),
            "names": list(self.names),
            "bounds": [[r.low, r.high] for r in self.ranges],
        }

    def design(self) -> np.ndarray:
        """Saltelli's design, `(n_runs, D)`, in SALib's order: block k is rows
        `k*block : (k+1)*block` (A_k, AB_k^1..D, [BA_k^1..D], B_k)."""
        from SALib.sample import sobol

        return sobol.sample(
            self.problem(),
            self.samples,
            calc_second_order=self.second_order,
            scramble=True,
            seed=self.seed,
        )

    @property
    def sweep(self) -> SweepSpec:
        """The runs as an explicit-points sweep, drawn once (a property of a frozen spec)."""
        return self._drawn[0]

    @property
    def design_seconds(self) -> float:
        """Wall seconds drawing the design took (SALib's sampler is a Python loop)."""
        return self._drawn[1]

    @functools.cached_property
    def _drawn(self) -> tuple[SweepSpec, float]:
        start = time.perf_counter()
        x = self.design()
        points = {name: x[:, i] for i, name in enumerate(self.names)}
        return SweepSpec(points=points, **self.settings), time.perf_counter() - start

    def to_dict(self) -> dict[str, Any]:
        """Plain data for `analysis.json` (the sweep's settings as its spec holds them)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["ranges"] = [dataclasses.asdict(r) for r in self.ranges]
        d["outputs"] = list(self.outputs)
        del d["settings"]
        return d


def _check_design_size(spec: SensitivitySpec) -> None:
    """Refuse, from the counts and before SALib draws anything, a design larger than an
    explicit-points sweep holds (`MAX_POINT_VALUES`: it is stored with the spec); the
    message gives the largest `samples` that fits."""
    d = len(spec.ranges)
    values = spec.n_runs * d
    if values <= MAX_POINT_VALUES:
        return
    largest = 1 << max(0, (MAX_POINT_VALUES // (spec.block * d)).bit_length() - 1)
    hint = (
        f"at most samples = {largest} with {d} range(s)"
        if largest >= MIN_SAMPLES
        else "fewer ranges"
    )
    raise ValueError(
        f"sensitivity: samples = {spec.samples} with {d} range(s) make {spec.n_runs} runs of "
        f"{d} value(s), {values:.3g} values; the runs' design is stored with the sweep's spec, "
        f"which holds at most {MAX_POINT_VALUES}: give {hint}"
    )


def _ranges(value: Any) -> tuple[Range, ...]:
    """`Range`s, from themselves or a mapping name -> (low, high); each name once."""
    if isinstance(value, Mapping):
        value = [Range(name, *_pair(name, bounds)) for name, bounds in value.items()]
    items = sequence("sensitivity: ranges", value)
    if not items or not all(isinstance(r, Range) for r in items):
        raise ValueError("sensitivity: ranges: give at least one Range (NAME=LOW:HIGH)")
    names = [r.name for r in items]
    for name in names:
        if names.count(name) > 1:
            raise ValueError(f"sensitivity: range {name!r} given twice")
    return tuple(items)


def _pair(name: Any, value: Any) -> tuple[Any, Any]:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ValueError(f"sensitivity: range {show(name)} must be (low, high), got {show(value)}")
    return value[0], value[1]


def _outputs(value: Any) -> tuple[str, ...]:
    """Metric names, each once."""
    outputs = tuple(
        string("sensitivity: outputs", o) for o in sequence("sensitivity: outputs", value)
    )
    for name in outputs:
        if name not in METRIC_NAMES:
            raise ValueError(
                f"sensitivity: output {name!r} is not a metric; metrics: {', '.join(METRIC_NAMES)}"
            )
    if not outputs or len(set(outputs)) != len(outputs):
        raise ValueError(f"sensitivity: outputs: give each metric once, got {list(outputs)}")
    return outputs


def _settings(value: Any, ranges: tuple[Range, ...]) -> dict[str, Any]:
    """The sweep's settings, checked as the sweep checks them, and the range names against
    the inputs its controllers take."""
    settings = table("sensitivity: settings", value)
    design = sorted(set(settings) & set(_DESIGN_FIELDS))
    if design:
        raise ValueError(
            f"sensitivity: {design[0]!r} is the sweep's design; the analysis makes its own"
        )
    known = {f.name for f in dataclasses.fields(SweepSpec)} - set(_DESIGN_FIELDS)
    unknown = sorted(set(settings) - known)
    if unknown:
        raise ValueError(
            f"sensitivity: unknown setting {unknown[0]!r}; known: {', '.join(sorted(known))}"
        )
    defaults = {f.name: f.default for f in dataclasses.fields(SweepSpec)}
    controllers = sequence(
        "sensitivity: controllers", settings.get("controllers", defaults["controllers"])
    )
    inputs = known_inputs(tuple(string("sensitivity: controllers", c) for c in controllers))
    for r in ranges:
        if r.name not in inputs:
            raise ValueError(f"sensitivity: unknown range {r.name!r}; known: {', '.join(inputs)}")
    # The settings as the sweep checks them (a range that is also fixed, say) and the
    # ranges' corners as it checks swept values (a plant mass <= 0, a negative noise std):
    # the design itself is drawn only when the runs are asked for.
    corners = SweepSpec(points={r.name: (r.low, r.high) for r in ranges}, **settings)
    validate_points(corners, sample_points(corners))
    return settings
