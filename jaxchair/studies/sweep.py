"""Sweeps: thousands of metrics-only rollouts on the batch engine, chunked, sharded, resumable.

`run_sweep(spec)` compiles one vmapped metrics-only rollout per controller (once per sweep,
never per chunk), shards each chunk over the local JAX devices (a 1-D mesh over the scenario
axis), and, given an output folder, writes every finished chunk atomically so an interrupted
run resumes where it stopped. The result is an `xarray.Dataset` with one dimension per grid
axis (or `sample`), a `controller` dimension and every SPEC metric as a variable.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxchair._validate import InputError, show
from jaxchair.control import DEFAULT_MODEL, get_controller
from jaxchair.io._cf import decode as cf_decode
from jaxchair.io._cf import encode as cf_encode
from jaxchair.io._cf import flag_attrs, global_attrs
from jaxchair.io._files import atomic_write_text
from jaxchair.io._space import named_write_errors
from jaxchair.io._store import (
    ChunkRejected,
    FolderError,
    FolderLock,
    atomic_path,
    check_folder,
    chunk_identity,
    chunk_name,
    clean,
    damaged,
    fingerprint,
    probe_lock,
    read_chunk,
    read_run_file,
    run_file_body,
    sweep_inventory,
    warn,
    warn_all,
    write_chunk,
)
from jaxchair.physics._params import PARAM_NAMES, TABLE_2
from jaxchair.sim._metrics import (
    METRIC_FLAG_MEANINGS,
    METRIC_LONG_NAMES,
    METRIC_NAMES,
    METRIC_NAN_MISSING,
    METRIC_UNITS,
)
from jaxchair.sim._realism import PUSH_NAMES, check_realism
from jaxchair.studies._precision import confirm
from jaxchair.studies.engine import (
    INDEX,
    Engine,
    _dtype,
    check_sweep_memory,
    default_chunk_size,
)
from jaxchair.studies.spec import LONG_NAMES, UNITS, SweepSpec

CONFIRMED = "confirmed_float64"
"""The variable of a `precision = "auto"` dataset: which scenarios were re-run in float64."""
RUN_FILE = "run.json"
DATASET_FILE = "sweep.nc"
SweepFolderError = FolderError
"""An output folder that holds another (or an unfinished, damaged, foreign or locked) run:
a `ValueError`, so the CLI reports it in one line."""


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


# -- the compiled batch ---------------------------------------------------------------


# -- durable folder ---------------------------------------------------------------------

SWEEP_FORMAT = "jaxchair-sweep"
CHUNKS = "chunks"
MAX_DEVICE_PADDING = 1024
"""A stored chunk size is at most the scenario count plus this much padding (the device
multiple): anything larger is not one `default_chunk_size` gives."""
_HINT = "use --overwrite to start the sweep again"


def _chunk_path(out: Path, controller: str, index: int) -> Path:
    return out / CHUNKS / chunk_name(controller, index)


def _chunk_arrays(spec: SweepSpec, n: int) -> dict[str, tuple[tuple[int, ...], tuple[Any, ...]]]:
    """The arrays a chunk of `n` scenarios holds: metrics (bool or the sweep's float type)."""
    dtypes = (np.bool_, _float_dtype(spec))
    return {**{m: ((n,), dtypes) for m in METRIC_NAMES}, "compute_seconds": ((), (np.float64,))}


def _float_dtype(spec: SweepSpec) -> str:
    """The float type a sweep computes in: float64 becomes float32 without JAX's x64 switch."""
    return str(np.dtype(jax.dtypes.canonicalize_dtype(_dtype(spec))))


def _layout(devices: list[Any]) -> str:
    """The devices a chunk is sharded over, e.g. `2 x cpu` (another count, other bits)."""
    kind = devices[0].device_kind
    return f"{len(devices)} x {devices[0].platform}" + (
        f" ({kind})" if kind != devices[0].platform else ""
    )


def _save_chunk(
    path: Path, metrics: dict[str, np.ndarray], seconds: float, identity: dict[str, Any]
) -> None:
    arrays = {**metrics, "compute_seconds": np.asarray(seconds, dtype=np.float64)}
    write_chunk(path, arrays, identity)  # atomic: a chunk file is complete or absent


def _load_chunk(
    path: Path, spec: SweepSpec, identity: dict[str, Any], ignore: tuple[str, ...] = ()
) -> tuple[dict[str, np.ndarray], float] | None:
    """A finished chunk, None if absent; `ChunkRejected` if it is damaged or not this one."""
    n = identity["hi"] - identity["lo"]
    arrays = read_chunk(path, identity, _chunk_arrays(spec, n), ignore=ignore)
    if arrays is None:
        return None
    seconds = float(arrays.pop("compute_seconds"))
    return arrays, seconds


def prepare_folder_check(out: Path, spec: SweepSpec, resume: bool, overwrite: bool) -> None:
    """Refuse, before any compute, an output folder `run_sweep` would refuse (also one
    another run holds locked)."""
    out = Path(out)
    if out.is_dir():
        probe_lock(out)
    _stored_chunk_size(out, spec, resume, overwrite)


def _read_run_file(out: Path, spec: SweepSpec) -> int:
    """The chunk size in `out`'s run file, validated like input; `SweepFolderError` if the
    file is damaged or holds another sweep."""
    path = out / RUN_FILE
    run = read_run_file(path, SWEEP_FORMAT, ("spec", "chunk_size"), _HINT)
    stored_spec, size = run["spec"], run["chunk_size"]
    if not isinstance(stored_spec, dict):
        raise damaged(path, f"its spec is a JSON {type(stored_spec).__name__}", _HINT)
    limit = spec.n_points + MAX_DEVICE_PADDING
    if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size < limit:
        raise damaged(path, f"chunk_size must be an integer in [1, {limit}), got {size!r}", _HINT)
    wanted = json.loads(spec.to_json())
    if stored_spec != wanted:
        raise SweepFolderError(
            f"output folder {str(out)!r} holds a different sweep ({spec_difference(stored_spec, wanted)}); "
            "use another folder or --overwrite"
        )
    return size


def spec_difference(stored: dict[str, Any], wanted: dict[str, Any], limit: int = 3) -> str:
    """Which fields of two spec documents differ, e.g. `chunk_size: 64 in the folder, 32
    here` (nested tables by dotted name, `limit` fields at most)."""
    diffs: list[str] = []

    def say(v: Any) -> str:
        return "not set" if v is _ABSENT or v is None else show(v, 40)

    def walk(a: Any, b: Any, where: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):
            for key in sorted(set(a) | set(b), key=str):
                walk(a.get(key, _ABSENT), b.get(key, _ABSENT), f"{where}.{key}" if where else key)
        elif a != b:
            diffs.append(f"{where}: {say(a)} in the folder, {say(b)} here")

    walk(stored, wanted, "")
    more = f"; and {len(diffs) - limit} more" if len(diffs) > limit else ""
    return "; ".join(diffs[:limit]) + more if diffs else "the specs differ"


_ABSENT = object()


def _stored_chunk_size(out: Path, spec: SweepSpec, resume: bool, overwrite: bool) -> int | None:
    """The chunk size of the run `out` holds for `spec` when resuming; None for a fresh run.
    Reads only: refuses a folder that is not a sweep's, or not one this call may use."""
    contents = check_folder(out, sweep_inventory())
    if contents is None or overwrite:
        if resume and not overwrite:
            raise SweepFolderError(f"nothing to resume in {str(out)!r}")
        return None
    if not (out / RUN_FILE).exists():
        if resume:
            raise SweepFolderError(f"nothing to resume in {str(out)!r} (no {RUN_FILE})")
        if contents.results:
            first = contents.results[0].relative_to(out)
            raise SweepFolderError(
                f"output folder {str(out)!r} has sweep files ({str(first)!r}) but no "
                f"{RUN_FILE}; use --overwrite"
            )
        return None
    size = _read_run_file(out, spec)
    if not resume:
        raise SweepFolderError(
            f"output folder {str(out)!r} already holds this sweep; use --resume to finish or reuse it, or --overwrite"
        )
    return size


def prepare_folder(
    out: Path, spec: SweepSpec, chunk_size: int, resume: bool, overwrite: bool
) -> int:
    """Make `out` ready for `spec`; returns the chunk size to use (a resumed run keeps its own).

    Call it holding the folder's lock: it deletes (on `overwrite`, only files a sweep writes)
    and writes `run.json`.
    """
    stored = _stored_chunk_size(out, spec, resume, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    # A resumed run drops only the temporary files of a killed one; a new run everything
    # a sweep writes (a fresh folder holds at most those temporary files and a lock file).
    clean(out, sweep_inventory(), results=stored is None)
    if stored is not None:
        return stored
    body = {"spec": json.loads(spec.to_json()), "chunk_size": chunk_size}
    atomic_write_text(out / RUN_FILE, json.dumps(run_file_body(SWEEP_FORMAT, body), indent=2))
    return chunk_size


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
      written; each chunk carries its identity and a checksum (`jaxchair.io._store`).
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
    with contextlib.ExitStack() as held:
        if out_path is not None:
            if process_index == 0:
                _stored_chunk_size(out_path, spec, resume, overwrite)  # before creating it
                held.enter_context(FolderLock(out_path, "jaxchair sweep"))
                chunk_size = prepare_folder(out_path, spec, chunk_size, resume, overwrite)
            if barrier is not None:
                barrier("jaxchair-sweep-prepared")
            if process_index != 0:
                chunk_size = _read_run_file(out_path, spec)
        return _run(
            spec,
            points,
            chunk_size,
            Engine(spec, chunk_size, devices),
            out_path,
            progress=progress,
            process_index=process_index,
            process_count=process_count,
            barrier=barrier,
            started=started,
        )


class _Chunks(NamedTuple):
    """What every step of a sweep's compute and assembly shares: how the scenarios are cut
    into chunks, where a chunk is stored and how one is computed."""

    spec: SweepSpec
    points: dict[str, np.ndarray]
    chunk_size: int
    engine: Engine
    out_path: Path | None
    run_id: str
    dtype: str
    layout: str

    @classmethod
    def of(
        cls,
        spec: SweepSpec,
        points: dict[str, np.ndarray],
        chunk_size: int,
        engine: Engine,
        out_path: Path | None,
    ) -> _Chunks:
        """The chunks of `spec`'s scenarios, with the run's identity their files carry."""
        run_id = fingerprint({"spec": json.loads(spec.to_json()), "chunk_size": chunk_size})
        dtype, layout = _float_dtype(spec), _layout(engine.devices)
        return cls(spec, points, chunk_size, engine, out_path, run_id, dtype, layout)

    def bounds(self, i: int) -> tuple[int, int]:
        """The scenarios `lo:hi` of chunk `i`."""
        return i * self.chunk_size, min(self.spec.n_points, (i + 1) * self.chunk_size)

    def identity(self, controller: str, i: int) -> dict[str, Any]:
        """What a chunk's file must say it is (`jaxchair.io._store.chunk_identity`)."""
        return chunk_identity(self.run_id, controller, i, *self.bounds(i), self.dtype, self.layout)

    def load(self, job: tuple[str, int], ignore: tuple[str, ...] = ()) -> tuple[Any, str | None]:
        """A stored chunk (None if absent or unusable), and why it is unusable."""
        assert self.out_path is not None
        path = _chunk_path(self.out_path, *job)
        try:
            return _load_chunk(path, self.spec, self.identity(*job), ignore), None
        except ChunkRejected as exc:
            return None, f"chunk {path.relative_to(self.out_path)} {exc.reason}; recomputing it"

    def jobs(self, controller: str, indices: list[int]) -> Iterator[tuple[Any, dict, int]]:
        """The engine's jobs (`Engine.stream`) of chunks `indices` of `controller`."""
        for i in indices:
            lo, hi = self.bounds(i)
            yield (controller, i), {k: v[lo:hi] for k, v in self.points.items()}, lo

    def save(
        self, controller: str, i: int, metrics: dict[str, np.ndarray], seconds: float
    ) -> tuple[dict[str, np.ndarray], float]:
        """Chunk `i`'s computed metrics, saved when the sweep has a folder."""
        if self.out_path is not None:
            path = _chunk_path(self.out_path, controller, i)
            _save_chunk(path, metrics, seconds, self.identity(controller, i))
        return metrics, seconds

    def compute(self, controller: str, i: int) -> tuple[dict[str, np.ndarray], float]:
        """Chunk `i` of `controller`, timed, and saved when the sweep has a folder."""
        ((_, metrics, seconds),) = self.engine.stream(controller, self.jobs(controller, [i]))
        return self.save(controller, i, metrics, seconds)


_Held = dict[tuple[str, int], tuple[dict[str, np.ndarray], float]]
"""Chunks a process holds (loaded on resume or just computed), with their compute seconds."""


def _run(
    spec: SweepSpec,
    points: dict[str, np.ndarray],
    chunk_size: int,
    engine: Engine,
    out_path: Path | None,
    *,
    progress: bool,
    process_index: int,
    process_count: int,
    barrier: Callable[[str], None] | None,
    started: float,
) -> Any:
    """`run_sweep` once its folder is ready (and locked): compute, assemble, save."""
    n_chunks = -(-spec.n_points // chunk_size)
    # Controllers interleaved across processes, so each gets a mix of fast and slow ones;
    # a process computes its own chunks controller by controller (`_compute_chunks`).
    jobs = [(c, i) for i in range(n_chunks) for c in spec.controllers]
    mine = jobs[process_index::process_count]
    chunks = _Chunks.of(spec, points, chunk_size, engine, out_path)
    results, todo = _stored_chunks(chunks, mine)
    bar_name = f"sweep {spec.n_points} x {len(spec.controllers)}" + (
        f" [process {process_index}]" if process_count > 1 else ""
    )
    _compute_chunks(chunks, mine, results, todo, progress, bar_name)
    if barrier is not None:
        barrier("jaxchair-sweep-computed")
    metrics, total_chunk_seconds = _assemble(chunks, jobs, results)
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


def _stored_chunks(chunks: _Chunks, mine: list[tuple[str, int]]) -> tuple[_Held, list]:
    """This process's chunks already on disk (a resumed run), and those left to compute;
    one warning line for each stored chunk that cannot be used."""
    results: _Held = {}
    problems: list[str] = []
    todo = []
    for job in mine:
        loaded, problem = chunks.load(job) if chunks.out_path is not None else (None, None)
        if loaded is None:
            todo.append(job)
            problems += [problem] if problem else []
        else:
            results[job] = loaded
    warn_all(problems)
    return results, todo


def _compute_chunks(
    chunks: _Chunks,
    mine: list[tuple[str, int]],
    results: _Held,
    todo: list[tuple[str, int]],
    progress: bool,
    desc: str,
) -> None:
    """Compute the chunks `todo` into `results`, behind a progress bar over all of `mine`."""
    # Plain tqdm: a text bar on stderr everywhere (tqdm.auto wants ipywidgets in notebooks).
    from tqdm import tqdm

    def size(i: int) -> int:
        lo, hi = chunks.bounds(i)
        return hi - lo

    bar = tqdm(
        total=sum(size(i) for _, i in mine),
        initial=sum(size(i) for _, i in results),
        unit="scenario",
        unit_scale=True,
        disable=not progress,
        desc=desc,
        smoothing=0.1,
    )
    try:
        for controller in dict.fromkeys(c for c, _ in todo):
            chunks.engine.prepare(controller)  # compile time is reported apart from compute
        for controller in dict.fromkeys(c for c, _ in todo):
            # One controller's chunks share the engine's lanes (early exit): a chunk is
            # saved as soon as its last scenario is done, in the order chunks finish.
            mine = [i for c, i in todo if c == controller]
            for (_, i), metrics, seconds in chunks.engine.stream(
                controller, chunks.jobs(controller, mine)
            ):
                results[(controller, i)] = chunks.save(controller, i, metrics, seconds)
                bar.update(size(i))
    finally:
        bar.close()


def _assemble(
    chunks: _Chunks, jobs: list[tuple[str, int]], results: _Held
) -> tuple[dict[str, dict[str, np.ndarray]], float]:
    """Every controller's metrics over all scenarios, and the chunks' total compute seconds.

    Reads from memory or from the chunk files (all processes' work). Another process's
    chunk is checked like a resumed one (its device layout is its own) and recomputed here
    if it is damaged or missing.
    """
    controllers = chunks.spec.controllers
    columns: dict[str, dict[str, list[np.ndarray]]] = {
        c: {m: [] for m in METRIC_NAMES} for c in controllers
    }
    total_chunk_seconds = 0.0
    for controller, i in jobs:
        held = results.get((controller, i))
        if held is None:  # another process's chunk
            assert chunks.out_path is not None
            held, problem = chunks.load((controller, i), ignore=("layout",))
            if held is None:
                path = _chunk_path(chunks.out_path, controller, i).relative_to(chunks.out_path)
                warn(problem or f"chunk {path} is missing after the sweep; computing it")
                held = chunks.compute(controller, i)
        metrics, seconds = held
        total_chunk_seconds += seconds
        for name in METRIC_NAMES:
            columns[controller][name].append(metrics[name])
    merged = {c: {m: np.concatenate(v) for m, v in cols.items()} for c, cols in columns.items()}
    return merged, total_chunk_seconds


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
    "auto"): which scenarios were re-run in float64, by controller."""
    import xarray as xr

    from jaxchair._version import __version__

    def axis_attrs(name: str) -> dict[str, str]:
        return {"units": UNITS.get(name, "1"), "long_name": LONG_NAMES.get(name, name)}

    if spec.grid:
        dims = ("controller", *[a.name for a in spec.grid])
        shape = tuple(a.count for a in spec.grid)
        coords: dict[str, Any] = {
            a.name: (a.name, a.values(), axis_attrs(a.name)) for a in spec.grid
        }
    else:
        dims = ("controller", "sample")
        shape = (spec.n_points,)
        coords = {
            "sample": (
                "sample",
                np.arange(spec.n_points),
                {"units": "1", "long_name": "index of the random sample"},
            )
        }
        coords.update({k: ("sample", v, axis_attrs(k)) for k, v in points.items()})
    coords["controller"] = ("controller", list(spec.controllers), {"long_name": "controller"})
    data_vars = {
        name: (
            dims,
            np.stack([metrics[c][name].reshape(shape) for c in spec.controllers]),
            metric_attrs(name),
        )
        for name in METRIC_NAMES
    }
    if confirmed is not None:
        data_vars[CONFIRMED] = (
            dims,
            np.stack([confirmed[c].reshape(shape) for c in spec.controllers]),
            flag_attrs(
                "confirmed in float64: the float32 run did not settle (fell, diverged, "
                "overran or still moved at the end), or a verdict was near its threshold "
                "or, on a grid, differed from a neighbour's, and these numbers are float64's",
                "float32 float64",
            ),
        )
    ds = xr.Dataset(data_vars, coords=coords)
    created = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    ds.attrs.update(
        {
            **global_attrs("jaxchair sweep", created, "run_sweep"),
            "spec": spec.to_json(),
            "design": spec.design,
            "models": json.dumps({c: DEFAULT_MODEL[c] for c in spec.controllers}),
            "jaxchair_version": __version__,
            "jax_version": jax.__version__,
            "created": created,
            **attrs,
        }
    )
    return ds


def metric_attrs(name: str) -> dict[str, Any]:
    """A metric's CF attributes: `units` and `long_name`, or a boolean's flag attributes."""
    if name in METRIC_FLAG_MEANINGS:
        return flag_attrs(METRIC_LONG_NAMES[name], METRIC_FLAG_MEANINGS[name])
    return {"units": METRIC_UNITS[name], "long_name": METRIC_LONG_NAMES[name]}


NAN_MISSING = METRIC_NAN_MISSING | {"boundary", "boundary_lower", "boundary_upper"}
"""Variables of sweep and boundary datasets in which NaN means "missing" (`_FillValue`):
metrics that can be "none", and the NaN padding of a boundary's transitions."""


def save_dataset(ds: Any, path: str | Path) -> None:
    """Write a sweep (or boundary) dataset as CF-1.10 NetCDF-4, atomically (no temporary
    file stays on failure); `load_dataset` reads it back as it was (`jaxchair.io._cf`)."""
    ds, encoding = cf_encode(ds, NAN_MISSING)
    with atomic_path(path) as tmp, named_write_errors(path, ds.nbytes):
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)  # hides ENOSPC and EFBIG


def load_dataset(path: str | Path) -> Any:
    """Read a sweep dataset (a folder written by `run_sweep`, or the `.nc` itself)."""
    import xarray as xr

    path = Path(path)
    if path.is_dir():
        path = path / DATASET_FILE
    if not path.exists():
        raise ValueError(f"no sweep dataset at {str(path)!r}")
    with xr.open_dataset(path, engine="netcdf4") as ds:
        return cf_decode(ds.load())


def spec_of(ds: Any) -> SweepSpec:
    """The `SweepSpec` a dataset was computed from."""
    return SweepSpec.from_dict(json.loads(ds.attrs["spec"]))
