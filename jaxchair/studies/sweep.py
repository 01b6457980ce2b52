"""Sweeps: thousands of metrics-only rollouts on the batch engine, chunked, sharded, resumable.

`run_sweep(spec)` compiles one vmapped metrics-only rollout per controller (once per sweep,
never per chunk), shards each chunk over the local JAX devices (a 1-D mesh over the scenario
axis), and, given an output folder, writes every finished chunk atomically so an interrupted
run resumes where it stopped. The result is an `xarray.Dataset` with one dimension per grid
axis (or `sample`), a `controller` dimension and every SPEC metric as a variable.

A sweep is a spec, its points (`sample_points`) and how to label the results
(`to_dataset`); the folder rules (lock, run file, chunks, resume, checksums) are the
durable-run layer's (`jaxchair.studies._durable`), the dataset is built and written in
`jaxchair.io`. This module owns the sweep folder's inventory.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxchair._validate import InputError, show
from jaxchair.control import CONTROLLERS, DEFAULT_MODEL, get_controller
from jaxchair.io import (
    CONFIRMED,
    NAN_MISSING,
    FolderError,
    Inventory,
    chunk_pattern,
    metric_attrs,
    read_dataset,
    save_dataset,
    sweep_dataset,
)
from jaxchair.physics import PARAM_NAMES, TABLE_2
from jaxchair.plotting import SWEEP_FIGURE_FILES, SWEEP_METRIC_MAPS
from jaxchair.sim import (
    PUSH_NAMES,
    check_realism,  # not on the sim face yet
)
from jaxchair.studies import _durable
from jaxchair.studies._durable import (
    CHUNKS,
    MAX_DEVICE_PADDING,
    RUN_FILE,
    Chunks,
    open_run,
    run_chunks,
    spec_difference,
)
from jaxchair.studies._precision import confirm
from jaxchair.studies.engine import (
    INDEX,
    Engine,
    check_sweep_memory,
    default_chunk_size,
)
from jaxchair.studies.spec import LONG_NAMES, UNITS, SweepSpec

DATASET_FILE = "sweep.nc"
SWEEP_FORMAT = "jaxchair-sweep"
SweepFolderError = FolderError
"""An output folder that holds another (or an unfinished, damaged, foreign or locked) run:
a `ValueError`, so the CLI reports it in one line."""
_HINT = "use --overwrite to start the sweep again"
__all__ = [
    "CHUNKS",
    "CONFIRMED",
    "DATASET_FILE",
    "MAX_DEVICE_PADDING",
    "NAN_MISSING",
    "RUN_FILE",
    "SWEEP_FORMAT",
    "SweepFolderError",
    "load_dataset",
    "metric_attrs",
    "prepare_folder",
    "prepare_folder_check",
    "run_sweep",
    "sample_points",
    "save_dataset",
    "spec_difference",
    "spec_of",
    "sweep_inventory",
    "to_dataset",
    "validate_points",
]

# -- points ---------------------------------------------------------------------------


def sample_points(spec: SweepSpec) -> dict[str, np.ndarray]:
    """The swept inputs of every scenario, flattened: axis name -> array of `n_points`.

    Grid: the Cartesian product in C order (the last axis fastest). Random: drawn from
    `jax.random.key(spec.seed)`, one independent key per axis, so the same seed gives the
    same samples on every machine. Points: the spec's own values.
    """
    if spec.points:
        return {name: np.asarray(values, dtype=np.float64) for name, values in spec.points.items()}
    if spec.grid:
        mesh = np.meshgrid(*[a.values() for a in spec.grid], indexing="ij")
        return {a.name: m.ravel() for a, m in zip(spec.grid, mesh, strict=True)}
    keys = jax.random.split(jax.random.key(spec.seed), len(spec.random))
    n = spec.samples
    out = {}
    for axis, key in zip(spec.random, keys, strict=True):
        if axis.distribution == "uniform":
            u = jax.random.uniform(key, (n,), dtype=jnp.float64)
        elif axis.distribution == "lhs":
            # Latin hypercube: one sample in each of n equal strata, strata in random order.
            k_perm, k_u = jax.random.split(key)
            strata = jax.random.permutation(k_perm, n)
            u = (strata + jax.random.uniform(k_u, (n,), dtype=jnp.float64)) / n
        else:
            out[axis.name] = np.asarray(
                axis.a + axis.b * jax.random.normal(key, (n,), dtype=jnp.float64)
            )
            continue
        out[axis.name] = np.asarray(axis.a + (axis.b - axis.a) * u)
    return out


def validate_points(spec: SweepSpec, points: dict[str, np.ndarray]) -> None:
    """Refuse swept values that make a plant or gains non-physical (before any compute),
    naming the first scenario that does: its index, swept values and what is wrong."""
    n = spec.n_points
    fixed = spec.scenario_values
    # A push given as several pulses (equal-length tuples) gives every scenario those
    # pulses; a swept push name sets that field of each of them.
    pulses = max((len(v) for k, v in fixed.items() if isinstance(v, tuple)), default=0)

    def column(name: str, value: Any) -> np.ndarray:
        a = np.asarray(value, dtype=float)
        if pulses and name in PUSH_NAMES:
            return np.broadcast_to(a[:, None] if name in points else a, (n, pulses))
        return np.broadcast_to(a, (n,))

    columns = {k: column(k, v) for k, v in {**fixed, **points}.items()}

    def scenario(i: int) -> dict[str, Any]:  # one scenario's values, as plain numbers
        return {k: float(c[i]) if c.ndim == 1 else tuple(c[i].tolist()) for k, c in columns.items()}

    try:
        _check_values(spec, columns, points)
    except ValueError as whole:
        lo, hi = 0, n  # bisect to the first failing scenario: O(log n) vectorised checks
        while hi - lo > 1:
            mid = (lo + hi) // 2
            try:
                _check_values(spec, {k: c[lo:mid] for k, c in columns.items()}, points)
            except ValueError:
                hi = mid
            else:
                lo = mid
        try:
            _check_values(spec, scenario(lo), points)
        except ValueError as exc:
            values = ", ".join(f"{k} = {show(float(points[k][lo]), 24)}" for k in points)
            raise InputError(
                f"sweep spec: swept values out of range: scenario {lo} of {n} ({values}): {exc}"
            ) from None
        # No one scenario fails alone (not a check of ours): the whole design's message.
        raise InputError(f"sweep spec: swept values out of range: {whole}") from None


def _check_values(spec: SweepSpec, values: dict[str, Any], points: dict[str, Any]) -> None:
    """`ValueError` if any scenario of `values` (input name -> a column or a number) makes
    a non-physical plant, realism or gains (`points` names the swept inputs)."""
    nominal = TABLE_2.replace(**spec.params)
    plant = {k: values[k] for k in PARAM_NAMES if k in values}
    plant["m_b"] = values.get("m_b", nominal.m_b) + values["delta_m_b"]
    nominal.replace(**plant)
    # Push fields of several pulses, (scenarios, pulses), are checked as one row of pulses.
    flat = {k: np.ravel(v) if k in PUSH_NAMES and np.ndim(v) == 2 else v for k, v in values.items()}
    check_realism(flat, dt=spec.config.dt)
    for name in spec.controllers:
        controller = get_controller(name)
        swept = {k: values[k] for k in points if k in controller.gain_names}
        if swept:
            controller.make_gains(**{**spec.gains.get(name, {}), **swept})


# -- the sweep folder -------------------------------------------------------------------


def sweep_inventory() -> Inventory:
    """A sweep folder: `run.json`, `sweep.nc`, `chunks/CONTROLLER-NNNNNN.npz` and the
    pictures and summary `write_sweep_figures` (and so `jaxchair plot`) writes."""
    maps = {f"map_{metric}.png" for metric in SWEEP_METRIC_MAPS}
    return Inventory(
        "sweep",
        frozenset({RUN_FILE, DATASET_FILE, "stability_map.png", "summary.txt", *maps}),
        folders={CHUNKS: Inventory("sweep", patterns=(chunk_pattern(CONTROLLERS),))},
    )


PLOT_RECORD = "plot.json"
"""What `jaxchair plot` wrote in a folder that is not a sweep's: each file's checksums."""


def plot_inventory() -> Inventory:
    """A `jaxchair plot --out` folder that is not the sweep's own: the pictures and summary
    `write_sweep_figures` writes, and `plot.json`, the record of what plot wrote there."""
    return Inventory("plot", frozenset({*SWEEP_FIGURE_FILES, PLOT_RECORD}))


def _rules() -> _durable.Rules:
    return _durable.Rules("sweep", "jaxchair sweep", SWEEP_FORMAT, sweep_inventory(), _HINT)


def prepare_folder_check(out: Path, spec: SweepSpec, resume: bool, overwrite: bool) -> None:
    """Refuse, before any compute, an output folder `run_sweep` would refuse (also one
    another run holds locked)."""
    _durable.check_run(Path(out), _rules(), spec, resume, overwrite)


def prepare_folder(
    out: Path, spec: SweepSpec, chunk_size: int, resume: bool, overwrite: bool
) -> int:
    """Make `out` ready for `spec`; returns the chunk size to use (a resumed run keeps its own).

    Call it holding the folder's lock: it deletes (on `overwrite`, only files a sweep writes)
    and writes `run.json`.
    """
    return _durable.prepare_run(Path(out), _rules(), spec, chunk_size, resume, overwrite)


# -- the sweep --------------------------------------------------------------------------


def run_sweep(
    spec: SweepSpec,
    out: str | Path | None = None,
    *,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    process_index: int = 0,
    process_count: int = 1,
    barrier: Callable[[str], None] | None = None,
    devices: list[Any] | None = None,
) -> Any:
    """Run a sweep and return its `xarray.Dataset` (SPEC metric names as variables).

    Arguments:
    - `spec`: the `SweepSpec` (validated on construction; swept values checked here).
    - `out`: folder for durable results: `run.json`, finished chunks, `sweep.nc`. Without it
      everything stays in memory. The run holds the folder's lock until `sweep.nc` is
      written; each chunk carries its identity and a checksum (`jaxchair.io`).
    - `resume`: continue a run in `out` (same spec) from its finished chunks; a chunk that
      is damaged or not this run's is recomputed, with a warning line.
    - `overwrite`: replace whatever run `out` holds (deleting only files a sweep writes).
    - `progress`: show a progress bar (scenarios/s, ETA) on stderr.
    - `process_index`, `process_count`, `barrier`: multi-process runs (see
      `jaxchair.cli`'s `--coordinator`): each process computes every `process_count`-th chunk
      into the shared `out`; `barrier(name)` waits for all processes. Process 0 locks the
      folder and writes the dataset; every process returns it.
    - `devices`: JAX devices to shard each chunk over; default this process's local devices.
    """
    import xarray as xr  # noqa: F401 - fail early if missing

    started = time.perf_counter()
    devices = list(devices) if devices is not None else jax.local_devices()
    chunk_size = default_chunk_size(spec, len(devices))
    check_sweep_memory(spec, chunk_size)  # from the counts: before any point is drawn
    if spec.precision == "auto":
        _check_auto(spec, chunk_size, process_count)
    points = sample_points(spec)
    validate_points(spec, points)
    if progress:  # the size of the job, before any of it is done (a mistyped size shows)
        steps = spec.config.n_steps
        work = spec.n_points * len(spec.controllers) * steps
        print(
            f"jaxchair: {spec.n_points} scenarios x {len(spec.controllers)} controllers x "
            f"{steps} steps = {work:.3g} scenario-steps",
            file=sys.stderr,
        )
    out_path = Path(out) if out is not None else None
    if process_count > 1 and out_path is None:
        raise ValueError("a multi-process sweep needs an output folder shared by all processes")
    rules = _rules()
    with open_run(
        out_path,
        rules,
        spec,
        chunk_size,
        resume=resume,
        overwrite=overwrite,
        process_index=process_index,
        barrier=barrier,
    ) as chunk_size:
        engine = Engine(spec, chunk_size, devices)
        chunks = Chunks.of(spec, points, chunk_size, engine, out_path)
        bar_name = f"sweep {spec.n_points} x {len(spec.controllers)}" + (
            f" [process {process_index}]" if process_count > 1 else ""
        )
        metrics, total_chunk_seconds = run_chunks(
            chunks,
            progress=progress,
            desc=bar_name,
            process_index=process_index,
            process_count=process_count,
            barrier=barrier,
            barrier_prefix=rules.barrier_prefix,
        )
        attrs = _run_attrs(engine, chunk_size, total_chunk_seconds, started, process_count)
        confirmed = None
        if spec.precision == "auto":
            confirmed, attrs["float64_seconds"], attrs["float64_lane_steps_last_session"] = (
                _confirm_in_float64(spec, points, metrics, engine)
            )
        ds = to_dataset(spec, points, metrics, attrs=attrs, confirmed=confirmed)
        if out_path is not None and process_index == 0:
            save_dataset(ds, out_path / DATASET_FILE)
        return ds


def _check_auto(spec: SweepSpec, chunk_size: int, process_count: int) -> None:
    """Refuse a `precision = "auto"` sweep that cannot confirm in float64 here."""
    if not jax.config.jax_enable_x64:
        raise ValueError(
            "sweep spec: precision auto confirms in float64, which needs "
            'jax.config.update("jax_enable_x64", True) (the command line sets it)'
        )
    if process_count > 1:
        raise ValueError(
            "sweep spec: precision auto confirms on one process; run a multi-process "
            "sweep in float64 or float32"
        )
    check_sweep_memory(dataclasses.replace(spec, precision="float64"), chunk_size)


def _confirm_in_float64(
    spec: SweepSpec, points: dict[str, np.ndarray], metrics: dict, engine: Engine
) -> tuple[dict[str, np.ndarray], float, int]:
    """`precision = "auto"`: the float32 `metrics` with their untrusted scenarios re-run
    in float64 (in place); which were, by controller, the seconds it took and the steps
    its lanes integrated."""
    t0 = time.perf_counter()
    engine64 = Engine(
        dataclasses.replace(spec, precision="float64"), engine.chunk_size, engine.devices
    )

    def run(controller: str, chosen: dict[str, np.ndarray], index: np.ndarray) -> dict:
        if spec.has_noise:  # each keeps its own noise key
            chosen = {**chosen, INDEX: index}
        return engine64.run(controller, chosen)

    confirmed = confirm(spec, points, metrics, run)
    return confirmed, time.perf_counter() - t0, engine64.lane_steps


def _run_attrs(
    engine: Engine, chunk_size: int, compute_seconds: float, started: float, process_count: int
) -> dict[str, Any]:
    """The run's own attributes of its dataset: seconds of compute, wall and compile, the
    chunk size and the devices."""
    return {
        "compute_seconds": compute_seconds,
        "wall_seconds_last_session": time.perf_counter() - started,
        "compile_seconds": float(sum(engine.compile_seconds.values())),
        "stop_at": engine.spec.stop_at,
        # Steps integrated this session, lanes idle at a segment's end included (early
        # exit); the full horizon is n_steps per scenario and controller.
        "lane_steps_last_session": int(engine.lane_steps),
        "chunk_size": chunk_size,
        "devices": f"{len(engine.devices)} x {engine.devices[0].platform}"
        + (f" per process, {process_count} processes" if process_count > 1 else ""),
    }


def to_dataset(
    spec: SweepSpec,
    points: dict[str, np.ndarray],
    metrics: dict[str, dict[str, np.ndarray]],
    attrs: dict[str, Any],
    confirmed: dict[str, np.ndarray] | None = None,
) -> Any:
    """Label the flat per-controller metrics: grid axes as dimensions, or a `sample` dimension
    (random and explicit designs) with the inputs as its coordinates; `confirmed` (precision
    "auto"): which scenarios were re-run in float64, by controller (`jaxchair.io.sweep_dataset`)."""
    names = [a.name for a in spec.grid] or list(points)
    return sweep_dataset(
        metrics,
        spec.controllers,
        grid=[(a.name, a.values()) for a in spec.grid] or None,
        points=points,
        axis_attrs={
            n: {"units": UNITS.get(n, "1"), "long_name": LONG_NAMES.get(n, n)} for n in names
        },
        attrs={
            "spec": spec.to_json(),
            "design": spec.design,
            "models": json.dumps({c: DEFAULT_MODEL[c] for c in spec.controllers}),
            **attrs,
        },
        confirmed=confirmed,
    )


def load_dataset(path: str | Path) -> Any:
    """Read a sweep dataset (a folder written by `run_sweep`, or the `.nc` itself)."""
    path = Path(path)
    return read_dataset(path / DATASET_FILE if path.is_dir() else path)


def spec_of(ds: Any) -> SweepSpec:
    """The `SweepSpec` a dataset was computed from."""
    return SweepSpec.from_dict(json.loads(ds.attrs["spec"]))
