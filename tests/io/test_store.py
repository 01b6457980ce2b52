"""Durable result folders (`jaxchair.io`, `jaxchair.studies._durable`): damaged, foreign,
hostile and contended folders end in the undamaged result, a one-line warning or a
one-line refusal.

Every damaged-folder test copies one small finished sweep (6 points, chunks of 2, both
controllers), damages it and resumes; the result must be bitwise the undamaged dataset.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest
import xarray as xr

import jaxchair as jc
import jaxchair.io as store
from jaxchair.cli import main
from jaxchair.io import (
    FolderError,
    FolderLock,
    chunk_identity,
    fingerprint,
    save_dataset,
    write_chunk,
)
from jaxchair.plotting import write_sweep_figures
from jaxchair.runtime import enable_compilation_cache
from jaxchair.studies.engine import default_chunk_size
from jaxchair.studies.sweep import SweepFolderError, sweep_inventory
from jaxchair.studies.tune import HELDOUT_LABELS, tune_inventory

from ..helpers import hold_lock

# The tests that compute a sweep (or start from the finished one) are `slow`; the
# refusals of hostile folders and files, the lock and the names run in the quick loop.

SPEC = jc.SweepSpec(
    controllers=("hsmc", "qsmc"),
    grid=(jc.GridAxis("theta_b0", -0.3, 0.3, 6),),
    fixed={"omega_d": 10.0},
    chunk_size=2,
    config=jc.SimConfig(T=0.05, dt=1e-3),
)
OTHER = dataclasses.replace(SPEC, config=jc.SimConfig(T=0.06))  # another sweep, same chunk size
ARGV = ["sweep", "--theta-b0=-0.3:0.3:6", "--omega-d", "10", "--T", "0.05", "--dt", "0.001"]
ARGV += ["--chunk-size", "2", "--quiet"]
CHUNK = "chunks/qsmc-000001.npz"
TIMING = (
    "compute_seconds",
    "wall_seconds_last_session",
    "created",
    "compile_seconds",
    "history",
    "lane_steps_last_session",
    "float64_seconds",
    "float64_lane_steps_last_session",
)
TUNE = ["tune", "--T", "0.05", "--steps", "1", "--batch", "2", "--validation", "2"]
TUNE += ["--heldout", "none", "--baseline", "none", "--quiet"]
BOUNDARY = ["boundary", "--controllers", "hsmc", "--theta-b0=0.0:0.4:2", "--delta-m-b=-30:40:4"]
BOUNDARY += ["--omega-d", "10", "--T", "0.05", "--search", "delta_m_b", "--tol", "20", "--quiet"]


@pytest.fixture(scope="module", autouse=True)
def _compile_cache():
    # The CLI's persistent compilation cache (a directory of this test session, conftest):
    # every resume below compiles the same two programs.
    enable_compilation_cache()


def strip(ds: xr.Dataset, *also: str) -> xr.Dataset:
    """`ds` without the attributes that time a run (and `also`)."""
    ds = ds.copy()
    for key in (*TIMING, *also):
        ds.attrs.pop(key, None)
    return ds


def assert_same(folder: Path, reference: xr.Dataset, *also: str) -> None:
    xr.testing.assert_identical(strip(jc.load_dataset(folder), *also), strip(reference, *also))


def one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def host_devices() -> str:
    """The device count of this process's JAX, for subprocesses: the same layout, the
    same bits (another count can move the last bit, and a resume recomputes such chunks)."""
    return str(len(jax.local_devices()))


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).parents[2]), env.get("PYTHONPATH", "")])
    env["JAX_PLATFORMS"] = "cpu"
    env.pop("XLA_FLAGS", None)
    return env


@pytest.fixture(scope="module")
def ref_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("store") / "reference"
    jc.run_sweep(SPEC, folder, progress=False)
    return folder


@pytest.fixture(scope="module")
def reference(ref_dir) -> xr.Dataset:
    return jc.load_dataset(ref_dir)


@pytest.fixture(scope="module")
def other_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("store") / "other"
    jc.run_sweep(OTHER, folder, progress=False)
    return folder


@pytest.fixture
def copy(ref_dir, tmp_path) -> Path:
    folder = tmp_path / "sweep"
    shutil.copytree(ref_dir, folder)
    return folder


# -- damaged chunks ----------------------------------------------------------------------


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def _rewrite(path: Path, **identity_changes) -> None:
    """Rewrite a chunk with a changed identity and a checksum that matches it."""
    arrays = _arrays(path)
    identity = json.loads(str(arrays.pop(store.IDENTITY)))
    arrays.pop(store.CHECKSUM)
    write_chunk(path, arrays, {**identity, **identity_changes})


def truncated(path: Path, other: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def zero_length(path: Path, other: Path) -> None:
    path.write_bytes(b"")


def bit_flipped(path: Path, other: Path) -> None:
    data = bytearray(path.read_bytes())
    raw = _arrays(path)["energy_w"].tobytes()
    at = data.find(raw)
    assert at > 0
    data[at + len(raw) // 2] ^= 0x10  # inside the stored array: zip CRC and checksum see it
    path.write_bytes(bytes(data))


def values_changed(path: Path, other: Path) -> None:
    arrays = _arrays(path)  # a valid zip (new CRCs), the old identity and checksum
    arrays["energy_w"] = arrays["energy_w"] + 1.0
    np.savez(path, **arrays)


def array_missing(path: Path, other: Path) -> None:
    arrays = _arrays(path)
    del arrays["energy_w"]
    np.savez(path, **arrays)


def wrong_dtype(path: Path, other: Path) -> None:
    arrays = _arrays(path)
    identity = str(arrays.pop(store.IDENTITY))
    arrays.pop(store.CHECKSUM)
    arrays["energy_w"] = arrays["energy_w"].astype(np.float32)
    write_chunk(path, arrays, json.loads(identity))  # consistent checksum: the dtype check


def other_sweep(path: Path, other: Path) -> None:
    shutil.copy(other / CHUNK, path)


def other_index(path: Path, other: Path) -> None:
    shutil.copy(path.with_name("qsmc-000002.npz"), path)


def other_controller(path: Path, other: Path) -> None:
    shutil.copy(path.with_name("hsmc-000001.npz"), path)


def older_jaxchair(path: Path, other: Path) -> None:
    _rewrite(path, jaxchair="0.0.1")


def other_layout(path: Path, other: Path) -> None:
    _rewrite(path, layout="7 x cpu")


def no_identity(path: Path, other: Path) -> None:
    arrays = _arrays(path)  # a chunk as the first versions wrote it
    del arrays[store.IDENTITY], arrays[store.CHECKSUM]
    np.savez(path, **arrays)


def not_a_zip(path: Path, other: Path) -> None:
    path.write_bytes(b"PK\x03\x04" + os.urandom(300))


def pickled(path: Path, other: Path) -> None:
    np.save(path.with_suffix(""), np.array([{"evil": 1}], dtype=object), allow_pickle=True)
    path.with_suffix(".npy").replace(path)


@pytest.mark.slow
@pytest.mark.parametrize(
    "damage, reason",
    [
        (truncated, "is damaged"),
        (zero_length, "is damaged"),
        (bit_flipped, "is damaged"),
        (values_changed, "checksum does not match"),
        (array_missing, "other arrays"),
        (wrong_dtype, "energy_w is float32"),
        (other_sweep, "belongs to another sweep"),
        (other_index, "is chunk qsmc-2 (scenarios 4:6) of this sweep, not qsmc-1 (scenarios 2:4)"),
        (other_controller, "is chunk hsmc-1"),
        (older_jaxchair, "was computed by jaxchair 0.0.1"),
        (other_layout, "was computed on 7 x cpu"),
        (no_identity, "has no identity"),
        (not_a_zip, "is damaged"),
        (pickled, "is damaged"),
    ],
)
def test_a_damaged_or_foreign_chunk_is_recomputed_with_one_warning(
    copy, other_dir, reference, capsys, damage, reason
):
    damage(copy / CHUNK, other_dir)
    capsys.readouterr()
    jc.run_sweep(SPEC, copy, resume=True, progress=False)
    line = one_line(capsys.readouterr().err)
    assert line.startswith(f"jaxchair: warning: chunk {CHUNK} ") and reason in line, line
    assert line.endswith("; recomputing it")
    assert_same(copy, reference)
    jc.run_sweep(SPEC, copy, resume=True, progress=False)  # the chunk is good again
    assert capsys.readouterr().err == ""


@pytest.mark.slow
def test_cli_resume_warns_in_one_line_and_ends_in_the_undamaged_dataset(
    copy, other_dir, reference, capsys
):
    other_sweep(copy / CHUNK, other_dir)
    zero_length(copy / "chunks" / "hsmc-000002.npz", other_dir)
    (copy / "sweep.nc").unlink()
    assert main([*ARGV, "--out", str(copy), "--resume"]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 2, err
    assert f"chunk {CHUNK} belongs to another sweep; recomputing it" in err
    assert "chunk chunks/hsmc-000002.npz is damaged" in err
    assert_same(copy, reference)


@pytest.mark.slow
def test_many_rejected_chunks_are_counted_not_listed(copy, reference, capsys):
    for path in sorted((copy / "chunks").iterdir()):
        _rewrite(path, jax="0.0.1")
    jc.run_sweep(SPEC, copy, resume=True, progress=False)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 6 and all("was computed by jax 0.0.1" in line for line in lines)
    assert_same(copy, reference)
    store.warn_all([f"message {i}" for i in range(13)], limit=10)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 11 and "3 more" in lines[-1]


@pytest.mark.slow
def test_chunks_other_processes_wrote_are_checked_at_assembly(
    tmp_path, ref_dir, other_dir, reference, capsys
):
    """Process 0 of two: the other process's chunks appear at the barrier, one of another
    sweep and one missing; both are recomputed here, with a warning line each."""
    folder = tmp_path / "shared"

    def barrier(name: str) -> None:
        if name == "jaxchair-sweep-computed":  # process 1 computed every qsmc chunk
            for i in range(3):
                shutil.copy(ref_dir / f"chunks/qsmc-{i:06d}.npz", folder / "chunks")
            shutil.copy(other_dir / "chunks/qsmc-000000.npz", folder / "chunks")
            (folder / CHUNK).unlink()

    jc.run_sweep(SPEC, folder, progress=False, process_count=2, barrier=barrier)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2, lines
    assert "chunk chunks/qsmc-000000.npz belongs to another sweep; recomputing it" in lines[0]
    assert f"chunk {CHUNK} is missing after the sweep" in lines[1]
    assert_same(folder, reference, "devices")


# -- run.json ----------------------------------------------------------------------------

SPEC_DICT = json.loads(SPEC.to_json())


def _run_json(**changes) -> bytes:
    doc = {"format": "jaxchair-sweep", "format_version": 1, "spec": SPEC_DICT, "chunk_size": 2}
    doc.update(changes)
    return json.dumps({k: v for k, v in doc.items() if v is not ...}).encode()


@pytest.mark.parametrize(
    "content, needle",
    [
        (b"[1, 2]", "a JSON list"),
        (b'"run"', "a JSON str"),
        (b"", "not JSON"),
        (b'{"spec": ', "not JSON"),
        (b"\xff\xfe\x00garbage", "not UTF-8"),
        (b"[" * 100000 + b"]" * 100000, "run.json"),
        (_run_json(chunk_size=0), "chunk_size must be an integer"),
        (_run_json(chunk_size=None), "chunk_size must be an integer"),
        (_run_json(chunk_size="7"), "chunk_size must be an integer"),
        (_run_json(chunk_size=True), "chunk_size must be an integer"),
        (_run_json(chunk_size=2.0), "chunk_size must be an integer"),
        (_run_json(chunk_size=10**12), "chunk_size must be an integer"),
        (_run_json(chunk_size=...), "no 'chunk_size'"),
        (_run_json(spec=...), "no 'spec'"),
        (_run_json(spec="sweep"), "its spec is a JSON str"),
        (_run_json(spec=[SPEC_DICT]), "its spec is a JSON list"),
        (_run_json(format="jaxchair-tune"), "format 'jaxchair-tune'"),
        (_run_json(format_version="1"), "format_version '1'"),
        (_run_json(format_version=99), "newer jaxchair"),
        (_run_json(spec={**SPEC_DICT, "T": 1.0}), "holds a different sweep"),
    ],
)
@pytest.mark.parametrize("mode", ["--resume", None])
def test_a_hostile_run_json_is_one_line(tmp_path, capsys, content, needle, mode):
    folder = tmp_path / "sweep"
    (folder / "chunks").mkdir(parents=True)
    (folder / "run.json").write_bytes(content)
    assert main([*ARGV, "--out", str(folder), *([mode] if mode else [])]) == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith("jaxchair: error:") and needle in line, line
    assert "--overwrite" in line
    assert (folder / "run.json").read_bytes() == content  # refused: nothing touched
    with pytest.raises(SweepFolderError):
        jc.run_sweep(SPEC, folder, resume=True, progress=False)


@pytest.mark.slow
def test_a_run_json_without_format_marker_still_resumes(copy, reference, capsys):
    """The first versions wrote `{"spec", "chunk_size"}` only."""
    run = json.loads((copy / "run.json").read_text())
    assert run["format"] == "jaxchair-sweep" and run["format_version"] == 1
    assert run["jaxchair_version"] == jc.__version__
    (copy / "run.json").write_text(json.dumps({"spec": run["spec"], "chunk_size": 2}))
    (copy / "sweep.nc").unlink()
    jc.run_sweep(SPEC, copy, resume=True, progress=False)
    assert capsys.readouterr().err == ""
    assert_same(copy, reference)


# -- foreign content and --overwrite -------------------------------------------------------


def test_overwrite_refuses_a_folder_with_files_jaxchair_did_not_write(tmp_path, capsys):
    folder = tmp_path / "mine"
    (folder / "chunks").mkdir(parents=True)
    (folder / "chunks" / "mine.npz").write_bytes(b"the user's data")
    (folder / "chunks" / "qsmc-000001.npz").write_bytes(b"looks like ours")
    (folder / "notes.txt").write_text("keep me")
    before = sorted(p.relative_to(folder) for p in folder.rglob("*"))
    for extra in (["--overwrite"], [], ["--resume"]):
        assert main([*ARGV, "--out", str(folder), *extra]) == 2
        line = one_line(capsys.readouterr().err)
        assert "'chunks/mine.npz'" in line and "'notes.txt'" in line, line
    with pytest.raises(SweepFolderError, match="does not write"):
        jc.run_sweep(SPEC, folder, overwrite=True, progress=False)
    assert sorted(p.relative_to(folder) for p in folder.rglob("*")) == before
    assert (folder / "chunks" / "mine.npz").read_bytes() == b"the user's data"


@pytest.mark.slow
def test_a_finished_sweep_with_a_foreign_file_is_refused(copy, capsys):
    (copy / "notes.txt").write_text("mine")
    (copy / "chunks" / "extra").mkdir()
    assert main([*ARGV, "--out", str(copy), "--overwrite"]) == 2
    line = one_line(capsys.readouterr().err)
    assert "'chunks/extra/'" in line and "'notes.txt'" in line
    assert (copy / "sweep.nc").exists() and (copy / CHUNK).exists()


@pytest.mark.slow
def test_a_symlink_is_never_followed(copy, tmp_path, capsys):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "qsmc-000001.npz").write_bytes(b"not in the sweep")
    shutil.rmtree(copy / "chunks")
    (copy / "chunks").symlink_to(elsewhere)
    assert main([*ARGV, "--out", str(copy), "--overwrite"]) == 2
    assert "'chunks'" in one_line(capsys.readouterr().err)
    assert (elsewhere / "qsmc-000001.npz").read_bytes() == b"not in the sweep"


@pytest.mark.slow
def test_overwrite_deletes_only_what_a_sweep_wrote(copy, tmp_path, reference, capsys):
    """A sweep folder holding every file a sweep and its maps write, stale chunks of a longer
    sweep and a killed run's temporary files: --overwrite clears it and starts again."""
    write_sweep_figures(jc.load_dataset(copy), copy)  # the maps and summary of a sweep
    (copy / "chunks" / "qsmc-000099.npz").write_bytes(b"of a longer sweep")
    (copy / "chunks" / ".qsmc-000003.npz.4242.tmp.npz").write_bytes(b"half")
    (copy / ".sweep.nc.4242.tmp").write_bytes(b"half")
    (copy / ".run.json.k2j_x9.tmp").write_bytes(b"half")
    (copy / store.LOCK_FILE).write_text("left by a killed run")
    store.check_folder(copy, sweep_inventory())  # every entry accounted for
    jc.run_sweep(SPEC, copy, overwrite=True, progress=False)
    names = sorted(str(p.relative_to(copy)) for p in copy.rglob("*"))
    chunks = [f"chunks/{c}-{i:06d}.npz" for c in SPEC.controllers for i in range(3)]
    assert names == sorted(["chunks", *chunks, "run.json", "sweep.nc"])
    assert_same(copy, reference)


@pytest.mark.slow
def test_an_empty_folder_is_fine_and_sweep_files_without_run_json_need_overwrite(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert jc.run_sweep(SPEC, empty, progress=False) is not None
    (empty / "run.json").unlink()
    assert main([*ARGV, "--out", str(empty)]) == 2
    assert "but no run.json; use --overwrite" in one_line(capsys.readouterr().err)
    assert main([*ARGV, "--out", str(empty), "--resume"]) == 2
    assert "nothing to resume" in one_line(capsys.readouterr().err)


# -- the lock ------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_held_lock_refuses_every_writer_and_a_stale_one_blocks_none(tmp_path, reference, capsys):
    folder = tmp_path / "busy"
    child = hold_lock(folder)
    try:
        holder = f"pid {child.pid} on host {socket.gethostname()}, test holder"
        for argv in (
            [*ARGV, "--out", str(folder)],
            [*ARGV, "--out", str(folder), "--overwrite"],
            [*TUNE, "--out", str(folder)],
            [*BOUNDARY, "--out", str(folder)],
        ):
            assert main(argv) == 2
            line = one_line(capsys.readouterr().err)
            assert "is in use by another jaxchair run" in line and holder in line, line
        with pytest.raises(FolderError, match=f"pid {child.pid}"):
            jc.run_sweep(SPEC, folder, progress=False)
    finally:
        child.kill()
        child.wait()
    assert (folder / store.LOCK_FILE).exists()  # left by the killed holder: stale
    jc.run_sweep(SPEC, folder, progress=False)
    assert not (folder / store.LOCK_FILE).exists()
    assert_same(folder, reference)


def test_the_lock_is_exclusive_within_a_process_too_and_reads_no_stale_content(tmp_path):
    (tmp_path / store.LOCK_FILE).write_bytes(b"\x00garbage, not ours")
    with FolderLock(tmp_path, "first"):
        info = json.loads((tmp_path / store.LOCK_FILE).read_text())
        assert info["pid"] == os.getpid() and info["command"] == "first"
        with pytest.raises(FolderError, match=f"pid {os.getpid()} on host"):
            FolderLock(tmp_path, "second").acquire()
        with pytest.raises(FolderError, match="in use"):
            store.probe_lock(tmp_path)
    store.probe_lock(tmp_path)
    with FolderLock(tmp_path, "third"):
        pass
    assert list(tmp_path.iterdir()) == []


SLOW_SWEEP = """
import sys, time
import jaxchair.studies.engine as sweep
run = sweep.Engine.run
def slow(self, *args, **kwargs):
    time.sleep(0.3)  # long enough for the second writer to try while this one holds the lock
    return run(self, *args, **kwargs)
sweep.Engine.run = slow
stream = sweep.Engine.stream
def slow_stream(self, *args, **kwargs):  # early exit computes chunks here, not in `run`
    for finished in stream(self, *args, **kwargs):
        time.sleep(0.3)
        yield finished
sweep.Engine.stream = slow_stream
from jaxchair.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_a_second_writer_is_refused_while_the_first_runs(tmp_path, reference, capsys):
    folder = tmp_path / "shared"
    first = subprocess.Popen(
        [sys.executable, "-c", SLOW_SWEEP, *ARGV, "--out", str(folder)]
        + ["--host-devices", host_devices()],
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not list(folder.glob("chunks/*.npz")) and time.monotonic() < deadline:
            assert first.poll() is None, first.stderr.read() if first.stderr else ""
            time.sleep(0.02)
        for extra in (["--overwrite"], ["--resume"], []):
            assert main([*ARGV, "--out", str(folder), *extra]) == 2
            line = one_line(capsys.readouterr().err)
            assert f"(pid {first.pid} on host {socket.gethostname()}, jaxchair sweep" in line
        _, err = first.communicate(timeout=120)
    finally:
        first.kill()
    assert first.returncode == 0, err
    assert_same(folder, reference)


KILLED_WRITING_NC = """
import os, signal, sys
import xarray as xr
real = xr.Dataset.to_netcdf
def dying(self, path, *args, **kwargs):
    real(self, path, *args, **kwargs)
    with open(path, "r+b") as f:  # half of the file, then kill -9
        f.truncate(os.path.getsize(path) // 2)
    os.kill(os.getpid(), signal.SIGKILL)
xr.Dataset.to_netcdf = dying
from jaxchair.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_kill_9_while_sweep_nc_is_written_then_resume(tmp_path, reference, capsys):
    folder = tmp_path / "killed"
    r = subprocess.run(
        [sys.executable, "-c", KILLED_WRITING_NC, *ARGV, "--out", str(folder)]
        + ["--host-devices", host_devices()],
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == -signal.SIGKILL, r.stderr
    assert not (folder / "sweep.nc").exists()
    assert [p.name for p in folder.glob(".sweep.nc.*.tmp")], "the half-written file"
    jc.run_sweep(SPEC, folder, resume=True, progress=False)
    assert capsys.readouterr().err == ""  # every chunk kept: same layout, same identity
    assert not list(folder.glob(".*.tmp")) and not (folder / store.LOCK_FILE).exists()
    assert_same(folder, reference)


@pytest.mark.slow
def test_save_dataset_leaves_no_temporary_file_on_failure(tmp_path, reference, monkeypatch):
    def failing(self, path, *args, **kwargs):
        Path(path).write_bytes(b"CDF\x01 half")
        raise OSError("No space left on device")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", failing)
    with pytest.raises(OSError, match="No space"):
        save_dataset(reference, tmp_path / "sweep.nc")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_chunk_size_is_capped_at_the_scenario_count():
    spec = dataclasses.replace(
        SPEC,
        grid=(jc.GridAxis("theta_b0", 0, 0.2, 5),),
        chunk_size=10**8,
        config=jc.SimConfig(T=0.01),
    )
    assert default_chunk_size(spec, 1) == 5 and default_chunk_size(spec, 2) == 6
    assert jc.run_sweep(spec, progress=False).attrs["chunk_size"] == 5 * len(jax.local_devices())


# -- tune folders ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "content, needle",
    [
        (b"[]", "not a tuning job"),
        (b"{", "not JSON"),
        (b"\xff\xff", "not UTF-8"),
        (b'{"controller": 3}', "no controller name"),
        (b'{"controller": "qsmc", "evil": 1}', "not a tuning job"),
        (b'{"controller": "qsmc"}', "already holds a tuning run of qsmc"),
    ],
)
def test_tune_refuses_a_folder_holding_a_run_or_a_hostile_job_json(
    tmp_path, capsys, content, needle
):
    (tmp_path / "job.json").write_bytes(content)
    assert main([*TUNE, "--out", str(tmp_path)]) == 2
    line = one_line(capsys.readouterr().err)
    assert "job.json" in line and needle in line and "--overwrite" in line, line


def test_tune_refuses_foreign_content_even_with_overwrite(tmp_path, capsys):
    (tmp_path / "gains.json").write_text("{}")
    assert main([*TUNE, "--out", str(tmp_path)]) == 2
    assert "but no job.json" in one_line(capsys.readouterr().err)
    (tmp_path / "heldout" / "tuned").mkdir(parents=True)
    (tmp_path / "heldout" / "tuned" / "notes.txt").write_text("mine")
    for extra in ([], ["--overwrite"]):
        assert main([*TUNE, "--out", str(tmp_path), *extra]) == 2
        line = one_line(capsys.readouterr().err)
        assert "'heldout/tuned/notes.txt'" in line and "tuning run" in line
    assert (tmp_path / "heldout" / "tuned" / "notes.txt").read_text() == "mine"
    assert (tmp_path / "gains.json").exists()


def test_clean_removes_every_file_a_tuning_run_writes_and_nothing_else(tmp_path):
    inventory = tune_inventory()
    for name in inventory.files:
        (tmp_path / name).write_text("x")
    (tmp_path / ".history.json.abc123.tmp").write_text("half")
    for label in HELDOUT_LABELS:
        sweep = tmp_path / "heldout" / label
        (sweep / "chunks").mkdir(parents=True)
        for name in ("run.json", "sweep.nc", "stability_map.png", "map_energy_w.png"):
            (sweep / name).write_text("x")
        (sweep / "chunks" / "qsmc-000000.npz").write_text("x")
    (tmp_path / "heldout" / "paper" / store.LOCK_FILE).write_text("")
    store.clean(tmp_path, inventory)
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    assert left == ["heldout", "heldout/paper", f"heldout/paper/{store.LOCK_FILE}"]


# -- boundary folders ------------------------------------------------------------------------


def test_boundary_refuses_foreign_content(tmp_path, capsys):
    (tmp_path / "boundary.nc").write_text("ours, rewritten")
    (tmp_path / "notes.txt").write_text("mine")
    assert main([*BOUNDARY, "--out", str(tmp_path)]) == 2
    line = one_line(capsys.readouterr().err)
    assert "'notes.txt'" in line and "boundary does not write" in line
    assert (tmp_path / "notes.txt").read_text() == "mine"


@pytest.mark.slow
def test_boundary_leaves_no_temporary_file_when_writing_fails(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "boundary"
    real = xr.Dataset.to_netcdf

    def failing(self, path, *args, **kwargs):
        Path(path).write_bytes(b"CDF\x01 half")
        raise OSError("No space left on device")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", failing)
    try:
        code = main([*BOUNDARY, "--out", str(folder)])
    except OSError:
        code = None
    assert code != 0
    capsys.readouterr()
    assert list(folder.iterdir()) == []  # no temporary file, no lock file
    monkeypatch.setattr(xr.Dataset, "to_netcdf", real)
    assert main([*BOUNDARY, "--out", str(folder)]) == 0
    assert sorted(p.name for p in folder.iterdir()) == ["boundary.nc", "boundary_map.png"]
    capsys.readouterr()
    assert main([*BOUNDARY, "--out", str(folder)]) == 2  # a boundary is not replaced unasked
    assert "already holds a boundary; use --overwrite" in one_line(capsys.readouterr().err)
    assert main([*BOUNDARY, "--out", str(folder), "--overwrite"]) == 0  # its own two files
    assert sorted(p.name for p in folder.iterdir()) == ["boundary.nc", "boundary_map.png"]
    capsys.readouterr()


# -- names ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, target",
    [
        (".sweep.nc.1234.tmp", "sweep.nc"),
        (".qsmc-000003.npz.1234.tmp.npz", "qsmc-000003.npz"),
        (".run.json.k2j_x9.tmp", "run.json"),
        ("sweep.nc.tmp", None),
        (".tmp", None),
        (".x..tmp", None),
        (".notes.txt.a-b.tmp", None),
    ],
)
def test_temporary_names(name, target):
    assert store.temp_target(name) == target


def test_chunk_identity_names_everything_that_changes_the_numbers():
    identity = chunk_identity("r", "qsmc", 3, 6, 8, "float64", "1 x cpu")
    assert tuple(identity) == store.IDENTITY_KEYS
    assert identity["jaxchair"] == jc.__version__ and identity["jax"] == jax.__version__
    assert fingerprint({"b": 1, "a": [1.0]}) == fingerprint({"a": [1.0], "b": 1})
