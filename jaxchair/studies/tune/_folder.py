"""The `jaxchair tune` folder: its rules on the durable-run layer (`tune_rules`: what it
may hold, `job.json` as its run file, checked before any compute and again under the lock),
the resume check against the stored `job.json`, and each search's checkpoint (its
`SearchState` after every iteration, checksummed, written whole or not at all, identified
by the job's fingerprint).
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
    Inventory,
    checked_identity,
    damaged,
    fingerprint,
    read_json_file,
    to_jsonable,
    warn,
    write_checked_npz,
    write_json,
)
from jaxchair.studies import _durable
from jaxchair.studies.sweep import sweep_inventory
from jaxchair.studies.tune._box import ScenarioBox, realism_table
from jaxchair.studies.tune._job import TuneJob
from jaxchair.studies.tune._search import SearchState

JOB_FILE = "job.json"
CHECKPOINTS = {"": "checkpoint.npz", "baseline_": "baseline_checkpoint.npz"}
"""Each search's state after its last iteration, by the prefix of its files."""
CHECKPOINT_FORMAT = "jaxchair-tune-checkpoint"
CHECKPOINT_VERSION = 1


HELDOUT_LABELS = ("paper", "tuned", "baseline")
"""The held-out sweeps of a tuning run, `heldout/<label>/`: each method's gains."""


def tune_inventory() -> Inventory:
    """A `jaxchair tune` folder (`run_tune_job`): its JSON files, report, pictures and the
    held-out sweeps `heldout/{paper,tuned,baseline}/`."""
    files = {
        JOB_FILE,
        "gains.json",
        "history.json",
        "baseline_gains.json",
        "baseline_history.json",
        *CHECKPOINTS.values(),
        "summary.json",
        "report.md",
        "heldout_maps.png",
        "objective.png",
    }
    heldout = Inventory("tuning run", folders=dict.fromkeys(HELDOUT_LABELS, sweep_inventory()))
    return Inventory("tuning run", frozenset(files), folders={"heldout": heldout})


_HINT = "pass --overwrite to replace the run in {out!r} or choose another folder"
# Tune's own wording of the layer's refusals (its CLI's messages, which scripts may match):
# they name the flags (`--out`, `--resume`) and, for a folder in use, the controller.
_WORDING = _durable.Wording(
    nothing="--resume: nothing to resume in {out!r} (no such folder)",
    no_run_file="--resume: nothing to resume in {out!r} (no {file})",
    orphans="--out {out!r} holds files of a tuning run ({first!r}) but no {file}; " + _HINT,
    already=(
        "--out {out!r} already holds a tuning run of {stored[controller]} ({file}); pass "
        "--resume to finish it, --overwrite to replace it, or choose another folder"
    ),
)


def _job_hint(out: Path) -> str:
    return _HINT.format(out=str(out))


def tune_rules() -> _durable.Rules:
    """The durable-run layer's rules of a tuning folder: `job.json` (the job, as
    `TuneJob.to_dict`, no format marker) is its run file; a resumed run keeps the stored
    document (`_read_job`), whose fingerprint its checkpoints carry."""
    return _durable.Rules(
        "tuning run",
        "jaxchair tune",
        "",  # job.json has no format marker: `_read_job` checks it is a tuning job
        tune_inventory(),
        _HINT,
        run_file=JOB_FILE,
        wording=_WORDING,
        read=_read_job,
        write=_write_job,
    )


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
    if resume and overwrite:
        raise FolderError("resume and overwrite exclude each other")
    _durable.check_run(Path(out), tune_rules(), job, resume, overwrite)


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


def _read_job(out: Path, rules: _durable.Rules, job: TuneJob, resume: bool) -> dict[str, Any]:
    """The folder's `job.json`, read like input (a damaged or hostile one is one line, never
    a traceback); with `resume`, refused unless it is `job`'s (`canonical_job`)."""
    previous = out / JOB_FILE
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
                f"--resume: the {rules.what} in {str(out)!r} was started with other "
                f"arguments: {differs}; give the same arguments, or --overwrite"
            )
    return doc


def _write_job(out: Path, rules: _durable.Rules, job: TuneJob, keep: Any) -> None:
    """A fresh run's `job.json`: the job as `TuneJob.to_dict` gives it."""
    write_json(out / rules.run_file, job.to_dict())


def canonical_job(doc: Any) -> Any:
    """A read `job.json` with its box's realism table re-encoded as this version writes it
    (`ScenarioBox.to_dict`): a folder whose table names an option at its ideal value
    (`motor_lag: 0`, which runs as no lag) or gives an integer still resumes. Anything it
    cannot read is left as it is, for `job_difference` to name.

    Arguments:
    - `doc`: the document read from `job.json`.
    """
    if isinstance(doc, dict) and "settings" in doc and "estimator" not in doc:
        doc = {**doc, "estimator": "first-order"}  # written before the choice: first order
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
