"""The durable-run layer: a study's chunks computed on `Engine.stream` into a folder that
can be trusted and resumed.

A study is a spec, its points and how to label the results; this module gives it the
folder rules (`jaxchair.io`: one writer under a lock, only the study's own files, files
complete or absent, chunks with their identity and a checksum):

- `Rules`: what one kind of study's folder is (its inventory, its run file: a chunked
  study's `run.json` by default, or a study's own reader and writer, as tune's `job.json`;
  the refusals' `Wording`).
- `check_run` refuses, before any compute, a folder a run would refuse; `open_run` locks
  it, prepares it (fresh, overwritten or resumed) and gives the chunk size to use.
- `run_chunks` computes the chunks a resumed run does not hold yet, saving each one as it
  finishes, and assembles every controller's metrics (multi-process runs included).
- `guarded` is the lock and clean-up alone, for studies whose result is one file
  (a boundary) or a folder of other runs (a sensitivity analysis).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from jaxchair._validate import show
from jaxchair.io import (
    ChunkRejected,
    FolderError,
    FolderLock,
    Inventory,
    atomic_write_text,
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
    warn,
    warn_all,
    write_chunk,
)
from jaxchair.sim import METRIC_NAMES
from jaxchair.studies.engine import Engine, _dtype

RUN_FILE = "run.json"
CHUNKS = "chunks"
MAX_DEVICE_PADDING = 1024
"""A stored chunk size is at most the scenario count plus this much padding (the device
multiple): anything larger is not one `default_chunk_size` gives."""


@dataclasses.dataclass(frozen=True)
class Wording:
    """What a study's folder refusals say: `str.format` templates over `out` (the folder,
    as a string), `what`, `file` (the run file's name), `first` (a file of the study's in
    a folder without a run file) and `stored` (what the study's run file reader returned).

    Arguments:
    - `nothing`: `--resume` with no folder.
    - `no_run_file`: `--resume` with a folder but no run file.
    - `orphans`: the study's files without a run file.
    - `already`: a folder holding a run, without `--resume` or `--overwrite`.
    """

    nothing: str = "nothing to resume in {out!r}"
    no_run_file: str = "nothing to resume in {out!r} (no {file})"
    orphans: str = (
        "output folder {out!r} has {what} files ({first!r}) but no {file}; use --overwrite"
    )
    already: str = (
        "output folder {out!r} already holds this {what}; use --resume to finish or reuse it, "
        "or --overwrite"
    )


RunReader = Callable[[Path, "Rules", Any, bool], Any]
"""Reads `out`'s run file for `spec` (`resume` or not), refusing a damaged one or, where the
study says so, another run's; returns what the run keeps (a chunked study: its chunk size)."""
RunWriter = Callable[[Path, "Rules", Any, Any], None]
"""Writes the run file of a fresh run of `spec`, keeping the given value (its chunk size)."""


@dataclasses.dataclass(frozen=True)
class Rules:
    """The folder rules of one kind of study run.

    Arguments:
    - `what`: the study, in messages ("sweep": "holds a different sweep").
    - `command`: who holds the lock, for whoever is refused ("jaxchair sweep").
    - `run_format`: the run file's `format` marker ("jaxchair-sweep").
    - `inventory`: every file such a folder may hold (the study's own: it passes it in).
    - `hint`: what to do about a damaged run file, ending its message.
    - `run_file`: the run file's name (`run.json`).
    - `wording`: the refusals' messages (`Wording`).
    - `read`, `write`: the study's own run file (`RunReader`, `RunWriter`); by default a
      chunked study's `run.json`, its spec and chunk size under `run_format`.
    """

    what: str
    command: str
    run_format: str
    inventory: Inventory
    hint: str
    run_file: str = RUN_FILE
    wording: Wording = Wording()
    read: RunReader | None = None
    write: RunWriter | None = None

    @property
    def barrier_prefix(self) -> str:
        return self.command.replace(" ", "-")

    def say(self, template: str, out: Path, **more: Any) -> str:
        """A `Wording` template filled in for `out`."""
        return template.format(out=str(out), what=self.what, file=self.run_file, **more)

    def read_run(self, out: Path, spec: Any, resume: bool) -> Any:
        """What `out`'s run file keeps (`RunReader`), by the study's reader or the default."""
        if self.read is not None:
            return self.read(out, self, spec, resume)
        return read_run(out, self, spec)

    def write_run(self, out: Path, spec: Any, keep: Any) -> None:
        """Write a fresh run's run file (`RunWriter`), by the study's writer or the default."""
        if self.write is not None:
            self.write(out, self, spec, keep)
            return
        body = {"spec": spec_document(spec), "chunk_size": keep}
        text = json.dumps(run_file_body(self.run_format, body), indent=2)
        atomic_write_text(out / self.run_file, text)


def spec_document(spec: Any) -> dict[str, Any]:
    """A spec as its run file stores it (the JSON of `spec.to_json()`)."""
    return json.loads(spec.to_json())


_ABSENT = object()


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


def read_run(out: Path, rules: Rules, spec: Any) -> int:
    """The chunk size in `out`'s run file, validated like input; `FolderError` if the
    file is damaged or holds another run."""
    path = out / rules.run_file
    run = read_run_file(path, rules.run_format, ("spec", "chunk_size"), rules.hint)
    stored_spec, size = run["spec"], run["chunk_size"]
    if not isinstance(stored_spec, dict):
        raise damaged(path, f"its spec is a JSON {type(stored_spec).__name__}", rules.hint)
    limit = spec.n_points + MAX_DEVICE_PADDING
    if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size < limit:
        raise damaged(
            path, f"chunk_size must be an integer in [1, {limit}), got {size!r}", rules.hint
        )
    wanted = spec_document(spec)
    if stored_spec != wanted:
        raise FolderError(
            f"output folder {str(out)!r} holds a different {rules.what} "
            f"({spec_difference(stored_spec, wanted)}); use another folder or --overwrite"
        )
    return size


def stored_chunk_size(out: Path, rules: Rules, spec: Any, resume: bool, overwrite: bool) -> Any:
    """What the run `out` holds for `spec` keeps when resuming (a chunked study: its chunk
    size); None for a fresh run. Reads only: refuses a folder that is not this study's, or
    not one this call may use."""
    contents = check_folder(out, rules.inventory)
    if contents is None or overwrite:
        if resume and not overwrite:
            raise FolderError(rules.say(rules.wording.nothing, out))
        return None
    if not (out / rules.run_file).exists():
        if resume:
            raise FolderError(rules.say(rules.wording.no_run_file, out))
        if contents.results:
            first = str(contents.results[0].relative_to(out))
            raise FolderError(rules.say(rules.wording.orphans, out, first=first))
        return None
    stored = rules.read_run(out, spec, resume)
    if not resume:
        raise FolderError(rules.say(rules.wording.already, out, stored=stored))
    return stored


def check_run(out: Path, rules: Rules, spec: Any, resume: bool, overwrite: bool) -> None:
    """Refuse, before any compute, an output folder `open_run` would refuse (also one
    another run holds locked)."""
    out = Path(out)
    if out.is_dir():
        probe_lock(out)
    stored_chunk_size(out, rules, spec, resume, overwrite)


def prepare_run(
    out: Path, rules: Rules, spec: Any, chunk_size: Any, resume: bool, overwrite: bool
) -> Any:
    """Make `out` ready for `spec`; returns the chunk size to use (a resumed run keeps its
    own; a study with its own run file, what its reader returns, else `chunk_size`).

    Call it holding the folder's lock: it deletes (on `overwrite`, only files the study
    writes) and writes the run file.
    """
    stored = stored_chunk_size(out, rules, spec, resume, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    # A resumed run drops only the temporary files of a killed one; a new run everything
    # the study writes (a fresh folder holds at most those temporary files and a lock file).
    clean(out, rules.inventory, results=stored is None)
    if stored is not None:
        return stored
    rules.write_run(out, spec, chunk_size)
    return chunk_size


@contextlib.contextmanager
def open_run(
    out: Path | None,
    rules: Rules,
    spec: Any,
    chunk_size: Any,
    *,
    resume: bool,
    overwrite: bool,
    process_index: int = 0,
    barrier: Callable[[str], None] | None = None,
) -> Iterator[Any]:
    """Hold `out` for one run of `spec` and give the chunk size to use.

    Process 0 checks the folder before creating it, takes its lock for the whole block and
    prepares it (`prepare_run`); the other processes of a multi-process run wait for it
    (`barrier`) and read the chunk size from its run file. Without `out` nothing is held.
    """
    with contextlib.ExitStack() as held:
        if out is not None:
            if process_index == 0:
                stored_chunk_size(out, rules, spec, resume, overwrite)  # before creating it
                held.enter_context(FolderLock(out, rules.command))
                chunk_size = prepare_run(out, rules, spec, chunk_size, resume, overwrite)
            if barrier is not None:
                barrier(f"{rules.barrier_prefix}-prepared")
            if process_index != 0:
                chunk_size = rules.read_run(out, spec, True)
        yield chunk_size


@contextlib.contextmanager
def guarded(out: Path, inventory: Inventory, command: str, *, results: bool) -> Iterator[Path]:
    """Hold `out`'s lock for the block, after deleting what `inventory` names (`results`)
    or only a killed run's temporary files; a folder holding anything else is refused."""
    with FolderLock(out, command):
        clean(out, inventory, results=results)
        yield out


def check_guarded(out: Path, inventory: Inventory) -> Any:
    """Refuse, before any compute, a folder `guarded` would refuse (in use, or holding what
    `inventory` does not name); what it holds (None if absent)."""
    if out.is_dir():
        probe_lock(out)
    return check_folder(out, inventory)


# -- the chunks -------------------------------------------------------------------------


def float_dtype(spec: Any) -> str:
    """The float type a study computes in: float64 becomes float32 without JAX's x64 switch."""
    return str(np.dtype(jax.dtypes.canonicalize_dtype(_dtype(spec))))


def layout(devices: list[Any]) -> str:
    """The devices a chunk is sharded over, e.g. `2 x cpu` (another count, other bits)."""
    kind = devices[0].device_kind
    return f"{len(devices)} x {devices[0].platform}" + (
        f" ({kind})" if kind != devices[0].platform else ""
    )


def chunk_arrays(spec: Any, n: int) -> dict[str, tuple[tuple[int, ...], tuple[Any, ...]]]:
    """The arrays a chunk of `n` scenarios holds: metrics (bool or the study's float type)."""
    dtypes = (np.bool_, float_dtype(spec))
    return {**{m: ((n,), dtypes) for m in METRIC_NAMES}, "compute_seconds": ((), (np.float64,))}


_Held = dict[tuple[str, int], tuple[dict[str, np.ndarray], float]]
"""Chunks a process holds (loaded on resume or just computed), with their compute seconds."""


class Chunks(NamedTuple):
    """What every step of a chunked run's compute and assembly shares: how the scenarios
    are cut into chunks, where a chunk is stored and how one is computed."""

    spec: Any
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
        spec: Any,
        points: dict[str, np.ndarray],
        chunk_size: int,
        engine: Engine,
        out_path: Path | None,
    ) -> Chunks:
        """The chunks of `spec`'s scenarios, with the run's identity their files carry."""
        run_id = fingerprint({"spec": spec_document(spec), "chunk_size": chunk_size})
        dtype, where = float_dtype(spec), layout(engine.devices)
        return cls(spec, points, chunk_size, engine, out_path, run_id, dtype, where)

    def bounds(self, i: int) -> tuple[int, int]:
        """The scenarios `lo:hi` of chunk `i`."""
        return i * self.chunk_size, min(self.spec.n_points, (i + 1) * self.chunk_size)

    def path(self, controller: str, i: int) -> Path:
        assert self.out_path is not None
        return self.out_path / CHUNKS / chunk_name(controller, i)

    def identity(self, controller: str, i: int) -> dict[str, Any]:
        """What a chunk's file must say it is (`jaxchair.io.chunk_identity`)."""
        return chunk_identity(self.run_id, controller, i, *self.bounds(i), self.dtype, self.layout)

    def load(self, job: tuple[str, int], ignore: tuple[str, ...] = ()) -> tuple[Any, str | None]:
        """A stored chunk (None if absent or unusable), and why it is unusable."""
        assert self.out_path is not None
        path = self.path(*job)
        identity = self.identity(*job)
        n = identity["hi"] - identity["lo"]
        try:
            arrays = read_chunk(path, identity, chunk_arrays(self.spec, n), ignore=ignore)
        except ChunkRejected as exc:
            return None, f"chunk {path.relative_to(self.out_path)} {exc.reason}; recomputing it"
        if arrays is None:
            return None, None
        seconds = float(arrays.pop("compute_seconds"))
        return (arrays, seconds), None

    def jobs(self, controller: str, indices: list[int]) -> Iterator[tuple[Any, dict, int]]:
        """The engine's jobs (`Engine.stream`) of chunks `indices` of `controller`."""
        for i in indices:
            lo, hi = self.bounds(i)
            yield (controller, i), {k: v[lo:hi] for k, v in self.points.items()}, lo

    def save(
        self, controller: str, i: int, metrics: dict[str, np.ndarray], seconds: float
    ) -> tuple[dict[str, np.ndarray], float]:
        """Chunk `i`'s computed metrics, saved when the run has a folder."""
        if self.out_path is not None:
            arrays = {**metrics, "compute_seconds": np.asarray(seconds, dtype=np.float64)}
            # atomic: a chunk file is complete or absent
            write_chunk(self.path(controller, i), arrays, self.identity(controller, i))
        return metrics, seconds

    def compute(self, controller: str, i: int) -> tuple[dict[str, np.ndarray], float]:
        """Chunk `i` of `controller`, timed, and saved when the run has a folder."""
        ((_, metrics, seconds),) = self.engine.stream(controller, self.jobs(controller, [i]))
        return self.save(controller, i, metrics, seconds)


def run_chunks(
    chunks: Chunks,
    *,
    progress: bool,
    desc: str,
    process_index: int = 0,
    process_count: int = 1,
    barrier: Callable[[str], None] | None = None,
    barrier_prefix: str = "jaxchair-sweep",
) -> tuple[dict[str, dict[str, np.ndarray]], float]:
    """Every controller's metrics over all scenarios, and the chunks' total compute seconds.

    This process computes its share of the chunks (every `process_count`-th, controllers
    interleaved), skipping those its folder already holds, then, after `barrier`, every
    process assembles all chunks.
    """
    n_chunks = -(-chunks.spec.n_points // chunks.chunk_size)
    # Controllers interleaved across processes, so each gets a mix of fast and slow ones;
    # a process computes its own chunks controller by controller (`_compute`).
    jobs = [(c, i) for i in range(n_chunks) for c in chunks.spec.controllers]
    mine = jobs[process_index::process_count]
    results, todo = _stored(chunks, mine)
    _compute(chunks, mine, results, todo, progress, desc)
    if barrier is not None:
        barrier(f"{barrier_prefix}-computed")
    return _assemble(chunks, jobs, results)


def _stored(chunks: Chunks, mine: list[tuple[str, int]]) -> tuple[_Held, list]:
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


def _compute(
    chunks: Chunks,
    mine: list[tuple[str, int]],
    results: _Held,
    todo: list[tuple[str, int]],
    progress: bool,
    desc: str,
) -> None:
    """Compute the chunks `todo` into `results`, behind a progress bar over all of `mine`."""
    # Plain tqdm: a text bar on stderr everywhere (tqdm.auto wants ipywidgets in notebooks).
    from tqdm import tqdm  # noqa: PLC0415 - only runs that compute pay for it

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
            own = [i for c, i in todo if c == controller]
            for (_, i), metrics, seconds in chunks.engine.stream(
                controller, chunks.jobs(controller, own)
            ):
                results[(controller, i)] = chunks.save(controller, i, metrics, seconds)
                bar.update(size(i))
    finally:
        bar.close()


def _assemble(
    chunks: Chunks, jobs: list[tuple[str, int]], results: _Held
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
                path = chunks.path(controller, i).relative_to(chunks.out_path)
                warn(problem or f"chunk {path} is missing after the sweep; computing it")
                held = chunks.compute(controller, i)
        metrics, seconds = held
        total_chunk_seconds += seconds
        for name in METRIC_NAMES:
            columns[controller][name].append(metrics[name])
    merged = {c: {m: np.concatenate(v) for m, v in cols.items()} for c, cols in columns.items()}
    return merged, total_chunk_seconds
