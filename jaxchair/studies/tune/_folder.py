"""The `jaxchair tune` folder: its rules (checked before any compute, and again under the
lock), the resume check against the stored `job.json`, and each search's checkpoint (its
`SearchState` after every iteration, checksummed, written whole or not at all).
"""

from __future__ import annotations

import dataclasses
import json
import struct
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from jaxchair.io import (
    CHECKSUM,
    IDENTITY,
    FolderError,
    check_folder,
    checked_identity,
    damaged,
    fingerprint,
    probe_lock,
    read_json_file,
    to_jsonable,
    warn,
    write_checked_npz,
)
from jaxchair.studies.sweep import tune_inventory
from jaxchair.studies.tune._box import ScenarioBox, realism_table
from jaxchair.studies.tune._job import TuneJob
from jaxchair.studies.tune._search import SearchState

JOB_FILE = "job.json"
CHECKPOINTS = {"": "checkpoint.npz", "baseline_": "baseline_checkpoint.npz"}
"""Each search's state after its last iteration, by the prefix of its files."""
CHECKPOINT_FORMAT = "jaxchair-tune-checkpoint"
CHECKPOINT_VERSION = 1


def _job_hint(out: Path) -> str:
    return f"pass --overwrite to replace the run in {str(out)!r} or choose another folder"


def check_out_folder(out: Path, job: TuneJob, overwrite: bool, resume: bool = False) -> None:
    """Refuse, before any compute, a folder `run_tune_job` would refuse: not a folder, in
    use by another run, holding entries a tuning run does not write, holding a tuning run
    already (unless `overwrite` or `resume`), or, with `resume`, holding none or one of
    another job (naming the first field that differs).

    Arguments:
    - `out`: the output folder.
    - `job`: the job to run (compared with the folder's `job.json` on `resume`).
    - `overwrite`, `resume`: as in `run_tune_job`; they exclude each other.
    """
    out = Path(out)
    if resume and overwrite:
        raise FolderError("resume and overwrite exclude each other")
    if out.is_dir():
        probe_lock(out)
    _check_folder(out, job, overwrite, resume)


def job_difference(stored: Any, current: Any, path: str = "") -> str | None:
    """The first field (dotted, e.g. `settings.steps`) where two `job.json` documents
    differ, with both values; None where they are equal.

    Arguments:
    - `stored`, `current`: the documents (`TuneJob.to_dict()` or a read `job.json`).
    - `path`: the dotted name of where they sit (for the recursion).
    """
    if isinstance(stored, dict) and isinstance(current, dict):
        for key in sorted(set(stored) | set(current)):
            where = f"{path}.{key}" if path else key
            if key not in stored or key not in current:
                side = "the stored job" if key not in stored else "this job"
                return f"{where} (absent from {side})"
            found = job_difference(stored[key], current[key], where)
            if found is not None:
                return found
        return None
    if stored == current and type(stored) is type(current):
        return None
    return f"{path or 'the job'} (stored {json.dumps(stored)}, now {json.dumps(current)})"


def _check_folder(out: Path, job: TuneJob, overwrite: bool, resume: bool) -> None:
    contents = check_folder(out, tune_inventory())
    if overwrite:
        return
    if contents is None:
        if resume:
            raise FolderError(f"--resume: nothing to resume in {str(out)!r} (no such folder)")
        return
    previous = out / JOB_FILE
    if previous.exists():
        # Read like input: a damaged or hostile job.json is one line, never a traceback.
        doc = read_json_file(previous, _job_hint(out))
        known = {f.name for f in dataclasses.fields(TuneJob)}
        if not isinstance(doc, dict) or not set(doc) <= known:
            raise damaged(previous, "not a tuning job", _job_hint(out))
        if not isinstance(doc.get("controller"), str):
            raise damaged(previous, "no controller name", _job_hint(out))
        if resume:
            # The same arguments or none: a resumed search must be the search that stopped.
            differs = job_difference(canonical_job(doc), job.to_dict())
            if differs is not None:
                raise FolderError(
                    f"--resume: the tuning run in {str(out)!r} was started with other "
                    f"arguments: {differs}; give the same arguments, or --overwrite"
                )
            return
        raise FolderError(
            f"--out {str(out)!r} already holds a tuning run of {doc['controller']} "
            f"({JOB_FILE}); pass --resume to finish it, --overwrite to replace it, or "
            "choose another folder"
        )
    if resume:
        raise FolderError(f"--resume: nothing to resume in {str(out)!r} (no {JOB_FILE})")
    if contents.results:
        first = contents.results[0].relative_to(out)
        raise FolderError(
            f"--out {str(out)!r} holds files of a tuning run ({str(first)!r}) but no "
            f"{JOB_FILE}; {_job_hint(out)}"
        )


def canonical_job(doc: Any) -> Any:
    """A read `job.json` with its box's realism table re-encoded as this version writes it
    (`ScenarioBox.to_dict`): a folder whose table names an option at its ideal value
    (`motor_lag: 0`, which runs as no lag) or gives an integer still resumes. Anything it
    cannot read is left as it is, for `job_difference` to name.

    Arguments:
    - `doc`: the document read from `job.json`.
    """
    box = doc.get("box") if isinstance(doc, dict) else None
    if not isinstance(box, dict) or not isinstance(box.get("realism"), dict):
        return doc
    try:
        realism, ranges = realism_table(box["realism"])
        table = ScenarioBox(realism=realism, realism_ranges=ranges).to_dict()["realism"]
    except ValueError:
        return doc
    return {**doc, "box": {**box, "realism": to_jsonable(table)}}


def job_fingerprint(out: Path, job: TuneJob, resume: bool) -> str:
    """The identity a run's checkpoints carry: the `fingerprint` of the folder's `job.json`
    as stored when resuming (which `canonical_job` matched to `job`), else of `job`."""
    if resume and (out / JOB_FILE).exists():
        return fingerprint(read_json_file(out / JOB_FILE, _job_hint(out)))
    return fingerprint(job.to_dict())


class _Run(NamedTuple):
    """What every stage of a tuning run shares."""

    job: TuneJob
    out: Path
    model: Any
    controller: Any
    start_gains: Any
    common: dict[str, Any]
    log: Callable[[str], None]
    resume: bool
    job_fingerprint: str | None = None  # of the folder's job.json; None: of `job`


def _devices() -> int:
    return len(jax.local_devices())


def _checkpoint_doc(run: _Run, prefix: str) -> dict[str, Any]:
    """What a checkpoint must match to be resumed from: this job, this search, as many
    devices (a batch split over another number of them sums in another order)."""
    return {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "job": run.job_fingerprint or fingerprint(run.job.to_dict()),
        "search": prefix or "gradient",
        "devices": _devices(),
    }


def _save_checkpoint(run: _Run, prefix: str) -> Callable[[SearchState], None]:
    """`on_checkpoint` of a search: its `SearchState`, whole or not at all (written under a
    temporary name and renamed), with a checksum over its identity, history and arrays."""

    def save(state: SearchState) -> None:
        # allow_nan: a history's NaN (an objective nothing finite went into) must come
        # back as NaN, not as the `null` of the strict JSON files, for the same history.
        doc = {
            **_checkpoint_doc(run, prefix),
            "history": state.history,
            "best": state.best,
            "stale": state.stale,
        }
        text = json.dumps(doc, allow_nan=True, separators=(",", ":"))
        arrays = {f"state_{k}": np.asarray(v) for k, v in state.arrays.items()}
        write_checked_npz(run.out / CHECKPOINTS[prefix], text, arrays)

    return save


class _Rejected(Exception):
    """A checkpoint that cannot be resumed from; the search starts again."""


def _load_checkpoint(run: _Run, prefix: str) -> SearchState | None:
    """The `SearchState` a resumed search goes on from: None for a fresh run or a missing
    checkpoint; a damaged checkpoint, or one of another job, is a warning and None (the
    search is recomputed); one made on another number of devices is refused."""
    path = run.out / CHECKPOINTS[prefix]
    if not run.resume or not path.exists():
        return None
    try:
        state, doc = _read_checkpoint(path)
        expected = _checkpoint_doc(run, prefix)
        for key in ("format", "format_version", "job", "search"):
            if doc.get(key) != expected[key]:
                raise _Rejected(f"its {key} is {doc.get(key)!r}, not {expected[key]!r}")
    except _Rejected as exc:
        warn(f"checkpoint {str(path)!r} {exc}; that search starts again")
        return None
    if doc.get("devices") != expected["devices"]:
        raise FolderError(
            f"--resume: {str(path)!r} was computed on {doc.get('devices')} device(s), this "
            f"run has {expected['devices']}; resume with --host-devices {doc.get('devices')} "
            "for the uninterrupted run's result"
        )
    return state


def _read_checkpoint(path: Path) -> tuple[SearchState, dict[str, Any]]:
    """A checkpoint file's state and identity; `_Rejected` if it is damaged."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if not {IDENTITY, CHECKSUM} <= set(data.files):
                raise _Rejected("is damaged (no identity)")
            text, stored_sum = str(data[IDENTITY]), str(data[CHECKSUM])
            arrays = {k: data[k] for k in data.files if k.startswith("state_")}
            if set(data.files) != {IDENTITY, CHECKSUM, *arrays}:
                raise _Rejected("is damaged (it holds other arrays)")
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, struct.error) as exc:
        raise _Rejected(f"is damaged ({type(exc).__name__})") from None
    doc = checked_identity(text, stored_sum, arrays, _Rejected)
    history, best, stale = (doc.get(k) for k in ("history", "best", "stale"))
    if not (
        isinstance(history, list)
        and all(isinstance(r, dict) for r in history)
        and (best is None or type(best) is int)
        and type(stale) is int
    ):
        raise _Rejected("is damaged (its state is not a search's)")
    state = SearchState(history, best, stale, {k[6:]: v for k, v in arrays.items()})
    return state, doc
