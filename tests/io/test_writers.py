"""Every writer puts a file in place whole, writes a stream (FIFO, character device) in
place, never writes through a link, and refuses, before any compute, a path no file system
takes.

Nothing here writes to `/dev/null` or any other device of the machine: the stream case is
a FIFO in a temporary folder, read by a thread (a device takes the same path in
`atomic_path`), and `/dev/null` is only looked at (`lstat`).
"""

from __future__ import annotations

import io
import json
import os
import stat
import threading
import types
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxchair import cli
from jaxchair.cli import main
from jaxchair.io import TargetError, atomic_path, save_dataset, target_kind, temp_path, write_chunk
from jaxchair.io._files import (
    FOLDER_ROOM,
    NAME_ROOM,
    check_path_name,
    check_writable,
    save_trajectory_netcdf,
    save_trajectory_npz,
    write_json,
)
from jaxchair.plotting import write_files

from ..cli.test_plot_cli import sweep_dataset

TRAJECTORY = {
    "t": np.arange(3) * 0.01,
    "q": np.zeros((3, 3)),
    "dq": np.ones((3, 3)),
    "alive": np.ones(3, bool),
}
FINAL = types.SimpleNamespace(q=np.zeros(3), dq=np.ones(3))


def _is_netcdf(content: bytes) -> bool:
    return content.startswith(b"\x89HDF")


def _figure(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxchair.plotting import save_figure

    fig = plt.figure(figsize=(1, 1))
    save_figure(fig, path, dpi=20)
    plt.close(fig)


# name -> (file name, write(path), check(bytes written))
WRITERS = {
    "json": ("m.json", lambda p: write_json(p, {"a": 1.5}), lambda b: json.loads(b) == {"a": 1.5}),
    "npz": (
        "t.npz",
        lambda p: save_trajectory_npz(p, TRAJECTORY, FINAL, {"model": "pendulum"}),
        lambda b: np.load(io.BytesIO(b))["q_final"].shape == (3,),
    ),
    "netcdf": (
        "t.nc",
        lambda p: save_trajectory_netcdf(p, TRAJECTORY, FINAL, {"model": "pendulum"}),
        _is_netcdf,
    ),
    "chunk": (
        "qsmc-000000.npz",
        lambda p: write_chunk(p, {"x": np.arange(2.0)}, {"run": "r"}),
        lambda b: np.load(io.BytesIO(b))["x"].tolist() == [0.0, 1.0],
    ),
    "figure": ("f.png", _figure, lambda b: b.startswith(b"\x89PNG")),
    "sweep dataset": ("sweep.nc", lambda p: save_dataset(sweep_dataset(), p), _is_netcdf),
    "plot's files": (
        "summary.txt",
        lambda p: write_files(p.parent, {p.name: b"qsmc: balanced"}),
        lambda b: b == b"qsmc: balanced",
    ),
}


@pytest.fixture(autouse=True)
def _private_tmp(tmp_path, monkeypatch):
    """The system temporary folder a stream's content is staged in, this test's own (to
    see that nothing stays behind)."""
    import tempfile

    staging = tmp_path / "system-tmp"
    staging.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(staging))
    return staging


def _read_fifo(path: Path) -> tuple[threading.Thread, list[bytes]]:
    got: list[bytes] = []

    def read() -> None:
        with open(path, "rb") as fh:
            got.append(fh.read())

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    return thread, got


@pytest.mark.parametrize("writer", WRITERS)
def test_a_fifo_is_written_in_place(tmp_path, writer):
    name, write, check = WRITERS[writer]
    fifo = tmp_path / name
    os.mkfifo(fifo)
    thread, got = _read_fifo(fifo)
    try:
        write(fifo)
    finally:
        thread.join(timeout=30)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode), "the FIFO was replaced"
    assert got and check(got[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([name, "system-tmp"])
    assert not any((tmp_path / "system-tmp").iterdir())


@pytest.mark.parametrize("writer", WRITERS)
def test_a_link_is_refused_and_its_target_untouched(tmp_path, writer):
    name, write, _ = WRITERS[writer]
    outside = tmp_path / "outside"
    outside.write_bytes(b"theirs")
    folder = tmp_path / "folder"
    folder.mkdir()
    (folder / name).symlink_to(outside)
    with pytest.raises(TargetError, match="symbolic link"):
        write(folder / name)
    assert outside.read_bytes() == b"theirs" and (folder / name).is_symlink()
    assert [p.name for p in folder.iterdir()] == [name]


@pytest.mark.parametrize("writer", WRITERS)
def test_a_regular_file_is_replaced_whole_and_a_planted_temp_link_not_followed(tmp_path, writer):
    name, write, check = WRITERS[writer]
    outside = tmp_path / "outside"
    outside.write_bytes(b"theirs")
    target = tmp_path / name
    target.write_bytes(b"old")
    suffix = ".npz" if name.endswith(".npz") else ""
    temp_path(target, suffix).symlink_to(outside)  # under the very name it will write
    write(target)
    assert check(target.read_bytes()) and outside.read_bytes() == b"theirs"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([name, "outside", "system-tmp"])


def test_failing_writes_leave_the_stream_and_no_staging_behind(tmp_path, _private_tmp):
    fifo = tmp_path / "f.json"
    os.mkfifo(fifo)
    with pytest.raises(RuntimeError), atomic_path(fifo) as tmp:
        tmp.write_text("half")
        raise RuntimeError
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and not any(_private_tmp.iterdir())


def test_what_is_neither_a_file_nor_a_stream_is_refused(tmp_path):
    import socket

    (tmp_path / "folder").mkdir()
    with pytest.raises(TargetError, match="is a folder"):
        write_json(tmp_path / "folder", {})
    sock = socket.socket(socket.AF_UNIX)
    try:
        sock.bind(str(tmp_path / "s"))
        with pytest.raises(TargetError, match="not a regular file, FIFO or character device"):
            write_json(tmp_path / "s", {})
    finally:
        sock.close()
    assert stat.S_ISSOCK(os.lstat(tmp_path / "s").st_mode)


def test_dev_null_is_a_stream():
    # lstat only: nothing is written to the machine's /dev/null.
    assert stat.S_ISCHR(os.lstat("/dev/null").st_mode)
    assert target_kind("/dev/null") == "stream"
    check_writable("/dev/null", "--json", folder=False)


# -- refused before compute ----------------------------------------------------------------

COMPONENT = st.one_of(
    # A length first, so long names (one to four bytes a character) are drawn as often
    # as short ones.
    st.integers(1, 300).flatmap(
        lambda n: st.text(st.sampled_from("aZ09-_. é€𝄞"), min_size=n, max_size=n)
    ),
    st.binary(min_size=1, max_size=12).map(os.fsdecode),  # names given by raw bytes
).filter(lambda c: c not in (".", "..") and "/" not in c and "\0" not in c)


def _encodes(name: str) -> bool:
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


@given(component=COMPONENT, folder=st.booleans())
def test_names_are_refused_exactly_when_no_result_could_be_written(tmp_path, component, folder):
    path = tmp_path / "n" / component
    limit = os.pathconf(tmp_path, "PC_NAME_MAX") - (0 if folder else NAME_ROOM)
    writable = _encodes(component) and len(component.encode("utf-8")) <= limit
    try:
        check_writable(path, "--out", folder=folder)
    except ValueError as exc:
        assert not writable and len(str(exc).splitlines()) == 1
        assert ("UTF-8" in str(exc)) != _encodes(component)
        return
    assert writable
    # Accepted: what a command then writes there works.
    target = path / "chunks" / "qsmc-000000.json" if folder else path
    try:
        write_json(target, {"ok": True})
        assert json.loads(target.read_text()) == {"ok": True}
    finally:
        for p in (target, target.parent, path):
            if p.is_dir():
                p.rmdir()
            elif p.exists():
                p.unlink()


def _path_of_length(base: Path, size: int) -> Path:
    """`base` and components of at most 200 bytes, `size` bytes in all."""
    path = base
    while (left := size - len(os.fsencode(path)) - 1) > 0:
        path = path / ("d" * min(200, left))
    assert len(os.fsencode(path)) == size
    return path


def test_a_path_near_path_max_is_refused_and_one_within_it_written(tmp_path):
    path_max = os.pathconf(tmp_path, "PC_PATH_MAX")
    near = _path_of_length(tmp_path, path_max - 1 - FOLDER_ROOM // 2)
    with pytest.raises(ValueError, match=f"paths of up to {path_max - 1} bytes"):
        check_path_name(near, "--out", folder=True)
    ok = _path_of_length(tmp_path, path_max - 1 - FOLDER_ROOM - 8)
    check_writable(ok, "--out", folder=True)  # room left for what is written inside
    write_json(ok / "chunks" / "qsmc-000000.json", {})
    assert (ok / "chunks" / "qsmc-000000.json").read_text() == "{}\n"


@pytest.fixture
def reached(monkeypatch) -> list:
    """Replaces the compute stage: a command that gets there has judged all its input."""
    calls: list = []
    monkeypatch.setattr(cli._app, "computing", lambda *a, **k: calls.append(a) or 0)
    return calls


SWEEP = ["sweep", "--theta-b0", "-0.1:0.1:2", "--T", "0.01", "--quiet", "--out"]


@pytest.mark.parametrize(
    "out, needle",
    [
        ("x" * 300, "300 bytes long"),
        (os.fsdecode(b"r\xe9sultats"), "not valid UTF-8"),
        ("a/" + "€" * 90, "270 bytes long"),
    ],
)
def test_sweep_refuses_an_unwritable_name_in_one_line(capsys, tmp_path, reached, out, needle):
    code = main([*SWEEP, str(tmp_path / out)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
    assert not reached and [p.name for p in tmp_path.iterdir()] == ["system-tmp"]


def test_simulate_refuses_a_linked_json_and_takes_a_fifo(capsys, tmp_path, reached):
    (tmp_path / "elsewhere.json").write_text("{}")
    (tmp_path / "link.json").symlink_to(tmp_path / "elsewhere.json")
    code = main(["simulate", "--T", "0.01", "--json", str(tmp_path / "link.json")])
    err = capsys.readouterr().err
    assert code == 2 and "symbolic link" in err and not reached, err
    os.mkfifo(tmp_path / "fifo.json")
    assert main(["simulate", "--T", "0.01", "--json", str(tmp_path / "fifo.json")]) == 0
    assert len(reached) == 1


def test_a_linked_lock_file_is_not_written_through(tmp_path):
    from jaxchair.io import LOCK_FILE, FolderError, FolderLock

    outside = tmp_path / "outside"
    outside.write_text("theirs")
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / LOCK_FILE).symlink_to(outside)
    with pytest.raises(FolderError, match="not a file"):
        FolderLock(folder, "jaxchair plot").acquire()
    assert outside.read_text() == "theirs"
