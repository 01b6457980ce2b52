"""Files written whole and one writer per folder: the ground rules of every result folder.

- **Complete or absent**: every file is written under a temporary name and renamed
  (`atomic_path`); temporary files of a killed run are recognised (`temp_target`) and
  removed.
- **One writer**: a run holds an exclusive `flock` on `.jaxchair.lock` in its folder from the
  folder check until its last result file is written (`FolderLock`); a second writer is
  refused before any compute, naming the holder. The kernel drops the lock when its process
  dies, so a lock file left by a killed run blocks nobody.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shlex
import shutil
import socket
import stat
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from jaxchair._validate import InputError

LOCK_FILE = ".jaxchair.lock"
WRITE_PROBE_PREFIX = ".jaxchair-probe-"
"""`jaxchair.io._files.check_writable`'s test file, there for an instant (or left by a kill)."""
WARNING_LIMIT = 10
"""Warnings printed one per line before the rest are counted in one line (a resume after
an upgrade can reject thousands of chunks for one reason)."""


class FolderError(InputError):
    """A result folder that cannot be used as asked (reported in one line, exit code 2, even
    when found only once the run has begun, e.g. a writer that took the lock meanwhile)."""


def warn(message: str) -> None:
    """Print `message` as one `jaxchair: warning:` line on stderr."""
    print(f"jaxchair: warning: {' '.join(message.split())}", file=sys.stderr, flush=True)


def warn_all(messages: list[str], limit: int = WARNING_LIMIT) -> None:
    """One warning line per message, the first `limit` of them; then one line for the rest."""
    for message in messages[:limit]:
        warn(message)
    if len(messages) > limit:
        warn(f"... and {len(messages) - limit} more chunks recomputed for the reasons above")


# -- writing files whole ----------------------------------------------------------------


def temp_path(path: Path, suffix: str = "") -> Path:
    """The temporary name `path` is written under: `.NAME.PID.tmp[SUFFIX]` beside it."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp{suffix}")


class TargetError(InputError):
    """An output path jaxchair will not write: a symbolic link (it would write outside the
    folder the user named), a folder, or a special file other than a stream (a block
    device, a socket). Bad input, so reported in one line with exit code 2."""


_STREAM_ALIASES = ("/dev/stdout", "/dev/stderr", "/dev/fd/", "/proc/self/fd/")
"""Links the kernel keeps to a process's own descriptors: writing to one writes where the
user pointed the descriptor (`--json /dev/stdout > out.json`), never into a folder."""


def target_kind(path: str | os.PathLike) -> str:
    """How `atomic_path` writes `path`: `"replace"` (absent or a regular file: a temporary
    file renamed onto it) or `"stream"` (a character device such as `/dev/null`, a FIFO,
    or one of the process's descriptor aliases such as `/dev/stdout`: written in place).

    `TargetError` for anything else: a symbolic link (to a file, a folder, or nowhere), a
    folder, a block device or a socket.
    """
    path = Path(path)
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return "replace"
    except OSError as exc:
        raise TargetError(f"{str(path)!r} cannot be examined ({exc.strerror or exc})") from None
    if stat.S_ISLNK(mode):
        try:
            final = os.stat(path).st_mode
        except OSError:
            final = None
        if final is not None and (
            stat.S_ISCHR(final)
            or stat.S_ISFIFO(final)
            or os.path.abspath(path).startswith(_STREAM_ALIASES)
        ):
            return "stream"
        raise TargetError(
            f"{str(path)!r} is a symbolic link: jaxchair does not write through links "
            "(name the file it points to, or remove the link)"
        )
    if stat.S_ISREG(mode):
        return "replace"
    if stat.S_ISCHR(mode) or stat.S_ISFIFO(mode):
        return "stream"
    if stat.S_ISDIR(mode):
        raise TargetError(f"{str(path)!r} is a folder, expected a file")
    raise TargetError(
        f"{str(path)!r} is not a regular file, FIFO or character device "
        "(jaxchair does not write block devices or sockets)"
    )


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """A temporary path to write `path`'s content to, then put in place when the block
    succeeds; removed when it raises, so no stray temporary file stays behind.

    Arguments:
    - `path`: the file to write (`target_kind` says how, or refuses it before the block).
    - `suffix`: ends the temporary name (chunk files end in `.npz` either way).

    - A regular file, or none yet: the content is renamed onto `path`, so `path` is
      complete or absent. A rename replaces a directory entry, so this never writes
      through a link; links are refused all the same, since replacing one silently would
      surprise whoever made it.
    - A stream (`/dev/null`, a FIFO, `/dev/stdout`): renaming onto it would replace the
      device or FIFO with a regular file (as root, `/dev/null` itself). Its content is
      copied in once complete instead, from a temporary file in the system's temporary
      folder (the stream's own folder, `/dev`, is not ours to write). Writers that need a
      seekable file (NetCDF, zip) work the same as for a regular file.
    """
    path = Path(path)
    if target_kind(path) == "stream":
        with tempfile.TemporaryDirectory(prefix="jaxchair-stream-") as folder:
            tmp = Path(folder) / f"content{suffix}"
            yield tmp
            # Appended, not truncated and never created: a FIFO or device takes it as is,
            # and `/dev/stdout` redirected to a file keeps what was printed before.
            with (
                open(tmp, "rb") as src,
                os.fdopen(os.open(path, os.O_WRONLY | os.O_APPEND), "wb") as dst,
            ):
                shutil.copyfileobj(src, dst)
        return
    tmp = temp_path(path, suffix)
    try:
        # A leftover of a killed run (or anything else under our temporary name, a link
        # included) goes first: writers open the name with O_CREAT, which follows links.
        tmp.unlink(missing_ok=True)
        yield tmp
        if target_kind(path) != "replace":  # changed under us while the content was made
            raise TargetError(f"{str(path)!r} changed into a link or special file meanwhile")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def temp_target(name: str) -> str | None:
    """The file a temporary name of ours (`.NAME.TAG.tmp[.npz]`) stands for, else None.

    TAG is a process id (`temp_path`), or `tempfile.mkstemp`'s random letters in files
    that versions before `atomic_path` left behind.
    """
    for ending in (".tmp", ".tmp.npz"):
        if name.startswith(".") and name.endswith(ending):
            stem, dot, tag = name[1 : -len(ending)].rpartition(".")
            if dot and stem and tag and all(c.isalnum() or c == "_" for c in tag):
                return stem
    return None


# -- the lock ---------------------------------------------------------------------------


def _holder(fd: int) -> str:
    """Who holds a lock, as its file says: "pid 123 on host h, jaxchair sweep, since T"."""
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode("utf-8"))
        return (
            f"pid {int(info['pid'])} on host {info['host']}, {info['command']}, "
            f"since {info['started']}"
        )
    except (OSError, ValueError, KeyError, TypeError):
        return "holder unknown: its lock file is empty or not ours"


def _busy(folder: Path, fd: int) -> FolderError:
    return FolderError(
        f"output folder {str(folder)!r} is in use by another jaxchair run ({_holder(fd)}); "
        "wait for it to finish or choose another folder"
    )


def _unopenable(folder: Path, exc: OSError) -> FolderError:
    """Why `folder`'s lock file cannot be opened for writing (`exc`): held by a live run
    (named), or stale, naming whoever left it and how to clear it."""
    path = folder / LOCK_FILE
    why = exc.strerror or str(exc)
    clear = f"if no jaxchair run uses the folder, remove it (rm -r {shlex.quote(str(path))})"
    try:
        regular = stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:  # no lock file: the folder itself refuses it
        return FolderError(f"cannot lock output folder {str(folder)!r} ({why})")
    if not regular:
        return FolderError(
            f"cannot lock output folder {str(folder)!r}: its {LOCK_FILE} is not a file "
            f"({why}); {clear}"
        )
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return FolderError(
            f"cannot lock output folder {str(folder)!r}: its lock file {LOCK_FILE} cannot "
            f"be opened ({why}) or read; {clear.replace('rm -r', 'rm')}"
        )
    try:
        try:  # flock ignores the open mode: a live holder's lock shows on a read-only file
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _busy(folder, fd)
        except OSError:
            pass
        holder = _holder(fd)
    finally:
        os.close(fd)
    left = "an unknown run (the file does not say whose)" if "unknown" in holder else holder
    return FolderError(
        f"cannot lock output folder {str(folder)!r}: its lock file {LOCK_FILE} is stale "
        f"(left by {left}; no run holds it now) and cannot be opened for writing ({why}); "
        + clear.replace("rm -r", "rm")
    )


class FolderLock:
    """An exclusive, non-blocking `flock` on `FOLDER/.jaxchair.lock`, held for one run.

    `acquire` creates the folder if needed and writes pid, host, command and start time into
    the lock file for whoever is refused. `release` (or leaving the `with` block) removes the
    file and drops the lock. Only the `flock` counts, never the file's existence: a file left
    by a killed process is locked again at once.
    """

    def __init__(self, folder: str | os.PathLike, command: str) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self.command = command
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        """Take the lock; `FolderError` naming the holder if another process has it."""
        self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(100):
            try:
                # Never through a link: the holder's details are written into the file.
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
            except OSError as exc:
                raise _unopenable(self.folder, exc) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                error = _busy(self.folder, fd)
                os.close(fd)
                raise error from None
            except OSError as exc:
                os.close(fd)
                raise FolderError(
                    f"cannot lock output folder {str(self.folder)!r} ({exc.strerror or exc})"
                ) from None
            # A releasing holder unlinks the file before unlocking it; a lock taken on the
            # unlinked file would exclude nobody, so it must still be the file at the path.
            try:
                current = os.stat(self.path)
            except FileNotFoundError:
                current = None
            if current is not None and os.path.samestat(os.fstat(fd), current):
                break
            os.close(fd)
        else:  # pragma: no cover - a hundred lost races in a row
            raise FolderError(f"cannot lock output folder {str(self.folder)!r}")
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": self.command,
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode("utf-8"), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Remove the lock file and drop the lock (nothing if not held)."""
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)  # before unlocking: see `acquire`
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def probe_lock(folder: Path) -> None:
    """Refuse (`FolderError` naming the holder) a folder another run holds locked; writes
    nothing. For an early refusal only: the run itself takes the lock with `FolderLock`."""
    try:
        fd = os.open(folder / LOCK_FILE, os.O_RDWR)
    except FileNotFoundError:  # no lock file: nobody to name
        return
    except OSError as exc:  # one this run could not take: refused now, not after compute
        raise _unopenable(folder, exc) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise _busy(folder, fd) from None
    except OSError:
        pass
    finally:
        os.close(fd)  # drops the probe's own lock, if it got one
