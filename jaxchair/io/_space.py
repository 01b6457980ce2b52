"""Name the cause of a write that failed for room: a full disk (ENOSPC) or the process's
file-size limit (EFBIG, `ulimit -f`).

The NetCDF writer (netCDF4 over HDF5) reports either as "NetCDF: HDF error" and drops the
errno. `named_write_errors` looks, after such a failure, at what the errno would have said:
the free space of the file's folder and `RLIMIT_FSIZE`, against the bytes the file needs.
"""

from __future__ import annotations

import contextlib
import errno
import os
import resource
from collections.abc import Iterator
from pathlib import Path

MARGIN = 2**20
"""Slack on the bytes a file needs (headers, metadata, the writer's own blocks): a folder
with less free space than the file plus this, or a size limit below it, is why it failed."""


def _size(n: float) -> str:
    return f"{n / 2**20:.3g} MiB" if n >= 2**20 else f"{n / 2**10:.3g} KiB"


def room_error(path: str | os.PathLike, needed: int) -> OSError | None:
    """The `OSError` (ENOSPC or EFBIG) a write of `needed` bytes to `path` would have met,
    or None if there is room for it (the failure was something else).

    Arguments:
    - `path`: the file being written (its folder's free space counts).
    - `needed`: about how many bytes the whole file takes.
    """
    path = Path(path)
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    if soft != resource.RLIM_INFINITY and soft < needed + MARGIN:
        return OSError(
            errno.EFBIG,
            f"File too large (EFBIG): the file-size limit (ulimit -f) is {_size(soft)}, "
            f"for a file of {_size(needed)} of data and its format's headers",
            str(path),
        )
    try:
        fs = os.statvfs(path.parent)
    except OSError:
        return None
    free = fs.f_bavail * fs.f_frsize
    if free < needed + MARGIN:
        return OSError(
            errno.ENOSPC,
            f"No space left on device (ENOSPC): {_size(free)} free in {str(path.parent)!r}, "
            f"for a file of {_size(needed)} of data and its format's headers",
            str(path),
        )
    return None


@contextlib.contextmanager
def named_write_errors(path: str | os.PathLike, needed: int) -> Iterator[None]:
    """Re-raise a failed write to `path` whose error hides its errno (netCDF4's
    `RuntimeError("NetCDF: HDF error")`) as the `OSError` ENOSPC or EFBIG it was, where
    `room_error` finds one; other errors pass unchanged.

    Arguments:
    - `path`: the file the block writes.
    - `needed`: about how many bytes the file takes (e.g. the dataset's `nbytes`).
    """
    try:
        yield
    except OSError as exc:
        if exc.errno is not None:  # it names its cause already
            raise
        cause = room_error(path, needed)
        if cause is None:
            raise
        raise cause from exc
    except RuntimeError as exc:
        cause = room_error(path, needed)
        if cause is None:
            raise
        raise cause from exc
