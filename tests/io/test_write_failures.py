"""Writes that fail for want of room, and locks that cannot be taken, say why in one line:
ENOSPC or EFBIG (the NetCDF writer says only "NetCDF: HDF error"), or a stale lock file,
whose it was and how to clear it. Fast: no sweep is computed here."""

from __future__ import annotations

import errno
import json
import os
import resource
import socket
import types
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from jaxchair.cli import main
from jaxchair.io import (
    LOCK_FILE,
    FolderError,
    FolderLock,
    _atomic,
    _space,
    probe_lock,
    save_dataset,
    write_chunk,
)
from jaxchair.io._files import save_trajectory_netcdf

from ..helpers import hold_lock


def _dataset(n: int = 200_000) -> xr.Dataset:
    return xr.Dataset({"x": ("i", np.random.default_rng(0).random(n))})  # 1.6 MB


def test_a_file_size_limit_is_named_efbig(tmp_path):
    """`ulimit -f` below the dataset: the real writer, its RuntimeError named EFBIG. Python
    ignores SIGXFSZ, so the write fails instead of killing the process."""
    path = tmp_path / "sweep.nc"
    ds = _dataset()
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, hard))
    try:
        with pytest.raises(OSError) as failed:
            save_dataset(ds, path)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert failed.value.errno == errno.EFBIG, failed.value
    assert "EFBIG" in str(failed.value) and "ulimit -f" in str(failed.value)
    assert isinstance(failed.value.__cause__, RuntimeError)  # netCDF4's "HDF error"
    assert list(tmp_path.iterdir()) == []  # no temporary file, no partial dataset


def test_a_trajectory_past_the_file_size_limit_is_named_efbig(tmp_path):
    n = 20_000
    trajectory = {"t": np.arange(n) * 1e-3, "q": np.zeros((n, 3)), "dq": np.ones((n, 3))}
    trajectory["alive"] = np.ones(n, bool)
    final = types.SimpleNamespace(q=np.zeros(3), dq=np.ones(3))
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, hard))
    try:
        with pytest.raises(OSError) as failed:
            save_trajectory_netcdf(tmp_path / "t.nc", trajectory, final, {"model": "pendulum"})
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert failed.value.errno == errno.EFBIG and "EFBIG" in str(failed.value)
    assert list(tmp_path.iterdir()) == []


def test_a_chunk_past_the_file_size_limit_says_efbig_itself(tmp_path):
    """Chunk files (zip) report the errno themselves; nothing is left half-written."""
    arrays = {"x": np.zeros(100_000)}
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, hard))
    try:
        with pytest.raises(OSError) as failed:
            write_chunk(tmp_path / "c.npz", arrays, {"run": "r"})
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert failed.value.errno == errno.EFBIG
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_is_named_enospc(tmp_path, monkeypatch):
    """A full disk cannot be made in a test: the writer fails as netCDF4 does on one and
    the folder reports no free space."""

    def full(self, *args, **kwargs):
        Path(args[0]).write_bytes(b"\x89HDF partial")
        raise RuntimeError("NetCDF: HDF error")

    class Statvfs:
        f_bavail, f_frsize = 3, 4096

    monkeypatch.setattr(xr.Dataset, "to_netcdf", full)
    monkeypatch.setattr(_space.os, "statvfs", lambda path: Statvfs())
    with pytest.raises(OSError) as failed:
        save_dataset(_dataset(), tmp_path / "sweep.nc")
    assert failed.value.errno == errno.ENOSPC and "ENOSPC" in str(failed.value)
    assert "12 KiB free" in str(failed.value) and "1.53 MiB of data" in str(failed.value)
    assert list(tmp_path.iterdir()) == []


def test_a_failure_with_room_to_spare_is_passed_on_unchanged(tmp_path, monkeypatch):
    def broken(self, *args, **kwargs):
        raise RuntimeError("NetCDF: Not a valid ID")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", broken)
    with pytest.raises(RuntimeError, match="Not a valid ID"):
        save_dataset(_dataset(10), tmp_path / "sweep.nc")


def test_an_oserror_that_names_its_errno_is_kept(tmp_path):
    with pytest.raises(OSError) as failed, _space.named_write_errors(tmp_path / "f", 10):
        raise OSError(errno.EACCES, "Permission denied")
    assert failed.value.errno == errno.EACCES


# -- locks ------------------------------------------------------------------------------

HOLDER = {"pid": 4242, "host": "elsewhere", "command": "jaxchair sweep", "started": "T0"}


@pytest.fixture
def unwritable_lock(monkeypatch):
    """Lock files that this user cannot open for writing (the tests run as root, whom
    permissions do not stop: `os.open` refuses as it would another user's file)."""
    real = os.open

    def fake(path, flags, *args, **kwargs):
        if Path(path).name == LOCK_FILE and flags & (os.O_RDWR | os.O_WRONLY):
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real(path, flags, *args, **kwargs)

    monkeypatch.setattr(_atomic.os, "open", fake)


def test_a_stale_lock_that_cannot_be_opened_says_whose_it_was(tmp_path, unwritable_lock):
    (tmp_path / LOCK_FILE).write_text(json.dumps(HOLDER))
    for attempt in (lambda: FolderLock(tmp_path, "me").acquire(), lambda: probe_lock(tmp_path)):
        with pytest.raises(FolderError) as refused:
            attempt()
        text = str(refused.value)
        assert "is stale" in text and "pid 4242 on host elsewhere, jaxchair sweep" in text
        assert "Permission denied" in text and f"rm {tmp_path / LOCK_FILE}" in text, text


def test_a_stale_lock_refuses_the_command_line_before_compute(tmp_path, unwritable_lock, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_FILE).write_text(json.dumps(HOLDER))
    argv = ["sweep", "--controllers", "qsmc", "--theta-b0", "0:0.1:2", "--T", "0.01"]
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "is stale" in err and "pid 4242" in err, err
    assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]


def test_a_lock_path_that_is_a_folder_says_how_to_clear_it(tmp_path):
    (tmp_path / LOCK_FILE).mkdir()  # not a file at all: opening it fails, reading too
    with pytest.raises(FolderError, match=r"is not a file \(Is a directory\).*rm -r "):
        FolderLock(tmp_path, "me").acquire()


def test_a_stale_lock_of_unknown_origin_says_so(tmp_path, unwritable_lock):
    (tmp_path / LOCK_FILE).write_bytes(b"\x00 not ours")
    with pytest.raises(FolderError, match=r"is stale \(left by an unknown run"):
        FolderLock(tmp_path, "me").acquire()


def test_a_live_holder_is_named_even_when_its_file_cannot_be_opened(tmp_path, monkeypatch):
    child = hold_lock(tmp_path)
    try:
        real = os.open

        def fake(path, flags, *args, **kwargs):
            if Path(path).name == LOCK_FILE and flags & os.O_RDWR:
                raise PermissionError(errno.EACCES, "Permission denied", str(path))
            return real(path, flags, *args, **kwargs)

        monkeypatch.setattr(_atomic.os, "open", fake)
        with pytest.raises(FolderError) as refused:
            FolderLock(tmp_path, "me").acquire()
        text = str(refused.value)
        assert "in use by another jaxchair run" in text and "stale" not in text
        assert f"pid {child.pid} on host {socket.gethostname()}, test holder" in text
    finally:
        child.kill()
        child.wait()
