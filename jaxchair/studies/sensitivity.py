"""Global sensitivity analysis: Sobol' indices of the metrics over ranges of the inputs.

Which uncertain quantity drives falls, pitch excursions and power? `sensitivity(ranges)`
answers with variance-based indices (Sobol' 2001): for an output Y and an input X_i drawn
uniformly from its range, independently of the others,

- the first-order index S1_i = Var(E[Y | X_i]) / Var(Y), the share of Y's variance that X_i
  explains alone, and
- the total index ST_i = E[Var(Y | X_~i)] / Var(Y), its share with every interaction it
  takes part in; ST_i ≈ 0 means X_i may be fixed anywhere in its range (Sobol' et al. 2007).

SALib does the statistics, so the estimators are the field's own, not ours: the design is
Saltelli's extension of the scrambled Sobol' sequence (`SALib.sample.sobol.sample`, Saltelli
2002: N(D+2) runs for D inputs, N(2D+2) with second-order indices), the indices are Saltelli
et al. (2010)'s estimators with bootstrap confidence intervals (`SALib.analyze.sobol.analyze`).
The runs are an explicit-points `SweepSpec` (`SweepSpec.points`) on the sweep engine
(`run_sweep`): chunked, sharded, and in a folder durable and resumable like any sweep.

Outputs that are not smooth. `balanced` is an indicator: its indices decompose the variance
p(1 − p) of balancing, so S1_i is how much knowing X_i alone moves the probability of
balance. Peaks and energies of runs that fall are "large" rather than precise (README, "How
far to trust the numbers"); `condition="balanced"` computes an output's indices among balanced
runs only (`analyze_output`).

Noise: where a noise std is ranged or set, every run draws its own noise (scenario i's key is
`sensing_key(noise_seed, i)`), so the realisation acts as one more, unlisted input and adds a
little to every total index; without noise, an input the model ignores has ST = 0 exactly.

References: I. M. Sobol' (2001), Math. Comput. Simul. 55, 271–280; A. Saltelli (2002), Comput.
Phys. Commun. 145, 280–297; A. Saltelli et al. (2010), Comput. Phys. Commun. 181, 259–270;
I. M. Sobol' et al. (2007), Reliab. Eng. Syst. Saf. 92, 957–960; J. Herman, W. Usher
(2017), SALib, J. Open Source Softw. 2(9), 97.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import resource
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxchair._validate import (
    MAX_SEED,
    InputError,
    boolean,
    integer,
    number,
    sequence,
    show,
    string,
    table,
)
from jaxchair.io._files import write_json
from jaxchair.io._store import (
    FolderError,
    FolderLock,
    Inventory,
    atomic_path,
    check_folder,
    clean,
    probe_lock,
    sweep_inventory,
)
from jaxchair.plotting import plot_indices
from jaxchair.sim._metrics import METRIC_NAMES
from jaxchair.studies.spec import MAX_POINT_VALUES, SweepSpec, known_inputs

DEFAULT_OUTPUTS = ("balanced", "max_abs_theta_b", "energy_w", "peak_abs_power_w")
CONDITIONS = ("balanced", "tracking")
MIN_SAMPLES = 8
"""The smallest base sample N: the bootstrap resamples N blocks, and below 8 its intervals
(and Sobol' balance) mean little."""
MIN_BLOCKS = 8
"""The fewest usable blocks (of D + 2 runs each) an output's indices are estimated from;
fewer (a condition few blocks meet) leaves them undefined (NaN) with a note."""
INDEX_KEYS = ("S1", "S1_conf", "ST", "ST_conf")
SWEEP_DIR = "sweep"
INDICES_FILE = "indices.json"
ANALYSIS_FILE = "analysis.json"
FIGURE_PREFIX = "sensitivity_"

Evaluator = Callable[[SweepSpec], Any]
"""`SweepSpec -> xarray.Dataset` with a `controller` and a `sample` dimension and every
output as a variable: `run_sweep` by default, a test function (Ishigami) in the tests."""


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
    from jaxchair.studies.sweep import sample_points, validate_points

    corners = SweepSpec(points={r.name: (r.low, r.high) for r in ranges}, **settings)
    validate_points(corners, sample_points(corners))
    return settings


# -- the analysis -----------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SensitivityResult:
    """A finished analysis.

    Arguments:
    - `spec`: the `SensitivitySpec`.
    - `indices`: controller -> output -> input -> `{S1, S1_conf, ST, ST_conf}` (plus `S2`
      and `S2_conf`, input -> value, with `second_order`); NaN where undefined.
    - `outputs`: controller -> output -> what the indices were estimated from: `blocks`
      used (of `spec.samples`), `runs`, `mean`, `std`, and a `note` where undefined.
    - `dataset`: the runs (`run_sweep`'s dataset, `sample` dimension) with the coordinates
      `block` (base sample) and `role` (`A`, `AB_<input>`, `BA_<input>`, `B`).
    - `seconds`: wall seconds of `sampling`, `runs`, `analysis`; `peak_rss_mb`.
    """

    spec: SensitivitySpec
    indices: dict[str, dict[str, dict[str, dict[str, Any]]]]
    outputs: dict[str, dict[str, dict[str, Any]]]
    dataset: Any
    seconds: dict[str, float]
    peak_rss_mb: float

    def to_dataset(self) -> Any:
        """The indices as an `xarray.Dataset`: `S1`, `S1_conf`, `ST`, `ST_conf` over
        `controller` x `output` x `input`."""
        import xarray as xr

        controllers, outputs, names = list(self.indices), self.spec.outputs, self.spec.names
        data = {
            key: (
                ("controller", "output", "input"),
                np.array(
                    [
                        [[self.indices[c][o][n][key] for n in names] for o in outputs]
                        for c in controllers
                    ],
                    dtype=float,
                ),
            )
            for key in INDEX_KEYS
        }
        coords = {"controller": controllers, "output": list(outputs), "input": list(names)}
        return xr.Dataset(data, coords=coords)


def analyze_output(
    spec: SensitivitySpec, y: np.ndarray, verdict: np.ndarray | None = None
) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """Sobol' indices of one output over `spec`'s design (SALib), and what they came from.

    Arguments:
    - `spec`: the analysis.
    - `y`: the output of every run, in the design's order (`n_runs`).
    - `verdict`: with a `spec.condition`, each run's value of that verdict.

    Saltelli's estimators need every block whole (A, the cross-samples, B of one base
    sample), so a block is used or dropped as a whole: dropped where the output is not
    finite (e.g. `t_fall` of a run that never fell) and, conditioned, where any of its runs
    did not balance. Conditioned indices are those of the output under the input law
    restricted to the blocks that balance throughout: exactly the Sobol' indices on the
    balanced region where that region is a box in the ranged inputs, an approximation where
    it is not (inputs that decide balance then look less influential). With fewer than
    `MIN_BLOCKS` blocks, or an output that does not vary, the indices are NaN with a note.
    """
    from SALib.analyze import sobol

    names = spec.names
    blocks = np.asarray(y, dtype=np.float64).reshape(spec.samples, spec.block)
    keep = np.isfinite(blocks).all(axis=1)
    if spec.condition is not None and verdict is not None:
        keep &= np.asarray(verdict, dtype=bool).reshape(spec.samples, spec.block).all(axis=1)
    used = blocks[keep].ravel()
    info: dict[str, Any] = {
        "blocks": int(keep.sum()),
        "runs": int(used.size),
        "mean": float(used.mean()) if used.size else float("nan"),
        "std": float(used.std()) if used.size else float("nan"),
        "note": None,
    }
    if info["blocks"] < MIN_BLOCKS:
        why = {"balanced": "balance throughout", "tracking": "track throughout"}.get(
            spec.condition or "", "are finite"
        )
        info["note"] = f"only {info['blocks']} of {spec.samples} blocks {why} (< {MIN_BLOCKS})"
    elif not np.ptp(used) > 0:
        info["note"] = "the output does not vary: its variance has no parts to share out"
    if info["note"] is not None:
        empty = dict.fromkeys(INDEX_KEYS, float("nan"))
        if spec.second_order:
            empty |= {"S2": {}, "S2_conf": {}}
        return {n: dict(empty) for n in names}, info
    si = sobol.analyze(
        spec.problem(),
        used,
        calc_second_order=spec.second_order,
        num_resamples=spec.num_resamples,
        conf_level=spec.conf_level,
        seed=spec.seed + 1,  # SALib draws an unseeded bootstrap for seed 0
    )
    out = {n: {k: float(si[k][i]) for k in INDEX_KEYS} for i, n in enumerate(names)}
    if spec.second_order:
        for key in ("S2", "S2_conf"):
            matrix = np.asarray(si[key], dtype=float)
            full = np.where(np.isnan(matrix), matrix.T, matrix)  # SALib fills j < k only
            for i, n in enumerate(names):
                out[n][key] = {m: float(full[i, j]) for j, m in enumerate(names) if j != i}
    return out, info


def analyze(
    spec: SensitivitySpec, ds: Any
) -> tuple[dict[str, dict[str, dict[str, dict[str, Any]]]], dict[str, dict[str, dict]]]:
    """Every controller's and output's indices from the runs `ds` (`analyze_output`)."""
    indices: dict[str, dict[str, dict[str, dict[str, Any]]]] = {}
    outputs: dict[str, dict[str, dict[str, Any]]] = {}
    for controller in [str(c) for c in ds["controller"].values]:
        run = ds.sel(controller=controller)
        verdict = run[spec.condition].values if spec.condition else None
        indices[controller], outputs[controller] = {}, {}
        for name in spec.outputs:
            indices[controller][name], outputs[controller][name] = analyze_output(
                spec, run[name].values, verdict
            )
    return indices, outputs


def roles(spec: SensitivitySpec) -> list[str]:
    """The role of each run of a block: `A`, `AB_<input>`, (`BA_<input>`,) `B`."""
    cross = [f"AB_{n}" for n in spec.names]
    if spec.second_order:
        cross += [f"BA_{n}" for n in spec.names]
    return ["A", *cross, "B"]


def _label(ds: Any, spec: SensitivitySpec) -> Any:
    return ds.assign_coords(
        block=("sample", np.repeat(np.arange(spec.samples), spec.block)),
        role=("sample", np.tile(roles(spec), spec.samples)),
    )


# -- the folder -------------------------------------------------------------------------


def _is_figure(name: str) -> bool:
    from jaxchair.control import CONTROLLERS

    stem = name.removeprefix(FIGURE_PREFIX).removesuffix(".png")
    return name.startswith(FIGURE_PREFIX) and name.endswith(".png") and stem in CONTROLLERS


def sensitivity_inventory() -> Inventory:
    """A sensitivity folder: `indices.json`, `analysis.json`, `sensitivity_<controller>.png`
    and the runs, a sweep folder `sweep/`."""
    return Inventory(
        "sensitivity analysis",
        frozenset({INDICES_FILE, ANALYSIS_FILE}),
        patterns=(_is_figure,),
        folders={SWEEP_DIR: sweep_inventory()},
    )


def check_out_folder(out: str | Path, sweep: SweepSpec, resume: bool, overwrite: bool) -> None:
    """Refuse, before any compute, a folder `sensitivity` would refuse: not a folder, in use,
    holding what an analysis does not write, or an analysis already (unless `resume`, which
    finishes or reuses its runs, or `overwrite`)."""
    from jaxchair.studies.sweep import prepare_folder_check

    out = Path(out)
    if resume and overwrite:
        raise InputError("resume and overwrite exclude each other")
    if out.is_dir():
        probe_lock(out)
    contents = check_folder(out, sensitivity_inventory())
    if contents is not None and contents.results and not (resume or overwrite):
        raise FolderError(
            f"output folder {str(out)!r} already holds a sensitivity analysis; use --resume "
            "to finish or reuse its runs, or --overwrite"
        )
    prepare_folder_check(out / SWEEP_DIR, sweep, resume=resume, overwrite=overwrite)


def sensitivity(
    ranges: Mapping[str, tuple[float, float]] | Sequence[Range] | SensitivitySpec,
    out: str | Path | None = None,
    *,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    evaluate: Evaluator | None = None,
    **options: Any,
) -> SensitivityResult:
    """Sobol' indices of the metrics over `ranges`, for every controller.

    Arguments:
    - `ranges`: name -> (low, high), `Range`s, or a whole `SensitivitySpec`.
    - `out`: folder for durable results: `indices.json`, `analysis.json`, a figure per
      controller, and the runs as a sweep folder `sweep/` (`run.json`, chunks,
      `sweep.nc`). Without it everything stays in memory.
    - `resume`: finish (or reuse) the runs in `out` of the same design and settings; the
      indices are computed again, so other `outputs` or `condition` cost no runs.
    - `overwrite`: replace the analysis `out` holds.
    - `progress`: show the sweep's progress bar.
    - `evaluate`: what runs the design (`SweepSpec -> Dataset`); default `run_sweep`.
    - `**options`: `SensitivitySpec`'s fields (`samples`, `seed`, `outputs`, `condition`,
      `second_order`, ...) and any `SweepSpec` setting (`controllers`, `fixed`, `config`,
      `realism`, ...), e.g. `sensitivity({"delta_m_b": (-30, 40)}, samples=512,
      controllers=("hsmc",), config=SimConfig(T=10.0))`.

    Example: `jc.sensitivity({"delta_m_b": (-20, 20), "l": (0.25, 0.35)})`.
    """
    spec = _spec(ranges, options)
    sweep = spec.sweep
    sampled = time.perf_counter()
    out_path = Path(out) if out is not None else None
    if out_path is not None:
        check_out_folder(out_path, sweep, resume, overwrite)
    with contextlib.ExitStack() as held:
        if out_path is not None:
            held.enter_context(FolderLock(out_path, "jaxchair sensitivity"))
            # The previous analysis's files (overwrite), or a killed run's temporary files.
            clean(out_path, sensitivity_inventory(), results=overwrite)
        if evaluate is None:
            from jaxchair.studies.sweep import run_sweep

            runs = out_path / SWEEP_DIR if out_path is not None else None
            ds = run_sweep(sweep, runs, resume=resume, overwrite=overwrite, progress=progress)
        else:
            ds = evaluate(sweep)
        computed = time.perf_counter()
        indices, outputs = analyze(spec, ds)
        result = SensitivityResult(
            spec,
            indices,
            outputs,
            _label(ds, spec),
            {
                "sampling": spec.design_seconds,
                "runs": computed - sampled,
                "analysis": time.perf_counter() - computed,
            },
            resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,  # KiB on Linux
        )
        if out_path is not None:
            write_results(result, out_path)
    return result


def _spec(ranges: Any, options: dict[str, Any]) -> SensitivitySpec:
    if isinstance(ranges, SensitivitySpec):
        if options:
            raise ValueError("sensitivity: give a SensitivitySpec or options, not both")
        return ranges
    fields = {f.name for f in dataclasses.fields(SensitivitySpec)} - {"ranges", "settings"}
    own = {k: v for k, v in options.items() if k in fields}
    settings = {k: v for k, v in options.items() if k not in fields}
    return SensitivitySpec(ranges, settings=settings, **own)


def write_results(result: SensitivityResult, out: Path) -> None:
    """`indices.json`, `analysis.json` and the figures, each written whole."""
    write_json(out / INDICES_FILE, result.indices)
    sweep_attrs = result.dataset.attrs
    write_json(
        out / ANALYSIS_FILE,
        {
            "format": "jaxchair-sensitivity",
            "analysis": result.spec.to_dict(),
            "problem": result.spec.problem(),
            "runs_per_controller": result.spec.n_runs,
            "roles": roles(result.spec),
            "sweep": json.loads(sweep_attrs.get("spec", "{}")) | {"points": "see sweep/sweep.nc"},
            "outputs": result.outputs,
            "seconds": result.seconds
            | {
                k: sweep_attrs[k]
                for k in ("compute_seconds", "compile_seconds")
                if k in sweep_attrs
            },
            "peak_rss_mb": result.peak_rss_mb,
            "devices": sweep_attrs.get("devices"),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        },
    )
    for controller in result.indices:
        path = out / f"{FIGURE_PREFIX}{controller}.png"
        fig = plot_indices(result, controller)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        import matplotlib.pyplot as plt

        plt.close(fig)


def load_indices(out: str | Path) -> dict[str, Any]:
    """The `indices.json` of a finished analysis folder (`FolderError` if unreadable)."""
    from jaxchair.io._store import read_json_file

    doc = read_json_file(Path(out) / INDICES_FILE, "run the analysis again with --overwrite")
    if not isinstance(doc, dict):
        raise FolderError(f"{str(Path(out) / INDICES_FILE)!r} is not a sensitivity result")
    return doc
