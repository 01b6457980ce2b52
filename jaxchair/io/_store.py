"""Durable result folders: what `sweep`, `tune` and `boundary` write there, and why it can be
trusted.

- **One writer**: a run holds an exclusive `flock` on `.jaxchair.lock` in its folder from the
  folder check until its last result file is written (`FolderLock`); a second writer is
  refused before any compute, naming the holder. The kernel drops the lock when its process
  dies, so a lock file left by a killed run blocks nobody.
- **Only our files**: each command's `Inventory` names every file it writes; a folder holding
  anything else is refused, and `clean` deletes only what the inventory names.
- **Complete or absent**: every file is written under a temporary name and renamed
  (`atomic_path`); temporary files of a killed run are recognised and removed.
- **Chunks know whose they are**: a chunk file carries its identity (which sweep, controller,
  scenarios and numerics made it) and a checksum of its arrays; `read_chunk` rejects, with a
  reason for a one-line warning, any chunk that is damaged or not the one asked for.
- **Run files are input**: `read_run_file` validates `run.json` like user input, so a
  damaged or hostile file is a one-line `FolderError`, never a traceback.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fcntl
import hashlib
import json
import os
import shutil
import socket
import stat
import struct
import sys
import tempfile
import time
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from jaxchair._validate import InputError, loads_json

FORMAT_VERSION = 1
"""Version of the run files and chunk files written here (`format_version`)."""
LOCK_FILE = ".jaxchair.lock"
WRITE_PROBE_PREFIX = ".jaxchair-probe-"
"""`jaxchair.io._files.check_writable`'s test file, there for an instant (or left by a kill)."""
MAX_RUN_FILE_BYTES = 16 * 2**20
"""Run files are a few KiB; a larger one is not ours (and is not read into memory)."""
WARNING_LIMIT = 10
"""Warnings printed one per line before the rest are counted in one line (a resume after
an upgrade can reject thousands of chunks for one reason)."""

IDENTITY = "_identity"
CHECKSUM = "_checksum"
IDENTITY_KEYS = (
    "format",
    "run",
    "dtype",
    "jaxchair",
    "jax",
    "jaxlib",
    "layout",
    "controller",
    "index",
    "lo",
    "hi",
)
"""A chunk's identity, compared in this order (the first difference names the reason)."""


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


# -- what a folder may hold -------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Inventory:
    """The entries a result folder of one kind may hold: every one written by jaxchair.

    Arguments:
    - `what`: what such a folder holds, for messages ("sweep", "tuning run").
    - `files`: exact file names.
    - `patterns`: predicates on other file names (chunk files).
    - `folders`: subfolder name -> what it may hold.

    Temporary files of any recognised name (`temp_target`) and the lock file are recognised
    too, in every folder.
    """

    what: str
    files: frozenset[str] = frozenset()
    patterns: tuple[Any, ...] = ()
    folders: Mapping[str, Inventory] = dataclasses.field(default_factory=dict)

    def recognises(self, name: str) -> bool:
        """Whether `name` is one of this folder's result files."""
        return name in self.files or any(match(name) for match in self.patterns)


@dataclasses.dataclass
class Contents:
    """What a folder holds, sorted by what jaxchair may do with it (paths are absolute but
    `unknown`, which is relative to the folder, for messages)."""

    results: list[Path] = dataclasses.field(default_factory=list)
    temporary: list[Path] = dataclasses.field(default_factory=list)
    locks: list[Path] = dataclasses.field(default_factory=list)
    folders: list[Path] = dataclasses.field(default_factory=list)
    unknown: list[str] = dataclasses.field(default_factory=list)


def scan(folder: Path, inventory: Inventory) -> Contents:
    """Sort every entry under `folder` (which must exist) by `inventory`.

    Symbolic links are never followed: a link is unknown content, so `clean` cannot reach
    outside the folder through one.
    """
    contents = Contents()

    def walk(path: Path, inv: Inventory, prefix: str) -> None:
        with os.scandir(path) as entries:
            for entry in sorted(entries, key=lambda e: e.name):
                name, full = entry.name, Path(entry.path)
                if entry.is_symlink():
                    contents.unknown.append(prefix + name)
                elif entry.is_dir(follow_symlinks=False):
                    if name in inv.folders:
                        walk(full, inv.folders[name], f"{prefix}{name}/")
                        contents.folders.append(full)  # after its entries: deepest first
                    else:
                        contents.unknown.append(f"{prefix}{name}/")
                elif not entry.is_file(follow_symlinks=False):
                    contents.unknown.append(prefix + name)
                elif name == LOCK_FILE:
                    contents.locks.append(full)
                elif name.startswith(WRITE_PROBE_PREFIX):
                    contents.temporary.append(full)
                elif inv.recognises(name):
                    contents.results.append(full)
                elif (target := temp_target(name)) is not None and inv.recognises(target):
                    contents.temporary.append(full)
                else:
                    contents.unknown.append(prefix + name)

    walk(folder, inventory, "")
    return contents


def check_folder(folder: Path, inventory: Inventory) -> Contents | None:
    """What `folder` holds (None if it does not exist); `FolderError` if it is not a folder
    or holds entries `inventory` cannot account for (naming one or two of them)."""
    if not folder.exists() and not folder.is_symlink():
        return None
    if not folder.is_dir():
        raise FolderError(f"output {str(folder)!r} exists and is not a folder")
    try:
        contents = scan(folder, inventory)
    except OSError as exc:
        raise FolderError(
            f"output folder {str(folder)!r} cannot be read ({exc.strerror or exc})"
        ) from None
    if contents.unknown:
        named = ", ".join(repr(u) for u in contents.unknown[:2])
        more = len(contents.unknown) - 2
        raise FolderError(
            f"output folder {str(folder)!r} holds entries a jaxchair {inventory.what} does "
            f"not write ({named}{f' and {more} more' if more > 0 else ''}); move them away "
            "or choose another folder"
        )
    return contents


def clean(folder: Path, inventory: Inventory, *, results: bool = True) -> None:
    """Delete from `folder` the files `inventory` names (`results`) and the temporary files
    of interrupted writes, then the subfolders left empty. Refuses (`check_folder`) a folder
    holding anything else, before deleting anything. Lock files stay: one may be held.
    """
    contents = check_folder(folder, inventory)
    if contents is None:
        return
    for path in (contents.results if results else []) + contents.temporary:
        path.unlink(missing_ok=True)
    if results:
        for path in contents.folders:
            with contextlib.suppress(OSError):  # not empty: a lock file, or a new file
                path.rmdir()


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
    import shlex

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


# -- run files --------------------------------------------------------------------------


def read_json_file(path: Path, hint: str) -> Any:
    """The JSON document at `path`; `FolderError` naming the file and `hint` if it cannot be
    read or parsed (missing, too large, not UTF-8, not JSON)."""
    try:
        if path.stat().st_size > MAX_RUN_FILE_BYTES:
            raise FolderError(f"{str(path)!r} is too large to be a jaxchair run file; {hint}")
        return loads_json(path.read_bytes().decode("utf-8"))
    except FolderError:
        raise
    except UnicodeDecodeError:
        why = "not UTF-8 text"
    except json.JSONDecodeError as exc:
        why = f"not JSON: {exc.msg} at line {exc.lineno}"
    except ValueError as exc:  # nested too deeply, or a NaN literal (strict JSON)
        why = str(exc)
    except OSError as exc:
        why = exc.strerror or str(exc)
    raise FolderError(f"{str(path)!r} is unreadable ({why}); {hint}") from None


def damaged(path: Path, why: str, hint: str) -> FolderError:
    """The one-line error for a run file that parses but is not what jaxchair wrote."""
    return FolderError(f"{str(path)!r} is damaged ({why}); {hint}")


def read_run_file(path: Path, format_name: str, required: tuple[str, ...], hint: str) -> dict:
    """A validated run file: a JSON object of format `format_name` (or of the first
    versions, which had no format marker) with the `required` keys.

    Arguments:
    - `path`: the file.
    - `format_name`: its `format` marker, e.g. `"jaxchair-sweep"`.
    - `required`: keys it must have; their values are the caller's to check.
    - `hint`: what to do about a bad file, ending every message ("use --overwrite").
    """
    doc = read_json_file(path, hint)
    if not isinstance(doc, dict):
        raise damaged(path, f"a JSON {type(doc).__name__}, not an object", hint)
    if "format" in doc or "format_version" in doc:
        if doc.get("format") != format_name:
            raise damaged(path, f"format {doc.get('format')!r}, not {format_name!r}", hint)
        version = doc.get("format_version")
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise damaged(path, f"format_version {version!r}", hint)
        if version > FORMAT_VERSION:
            raise FolderError(
                f"{str(path)!r} was written by a newer jaxchair (format_version {version}, "
                f"this one reads {FORMAT_VERSION}); {hint}"
            )
    missing = [k for k in required if k not in doc]
    if missing:
        raise damaged(path, f"no {', '.join(map(repr, missing))}", hint)
    return doc


def run_file_body(format_name: str, body: Mapping[str, Any]) -> dict[str, Any]:
    """`body` with the format marker and the jaxchair version in front (a run file)."""
    from jaxchair._version import __version__

    return {
        "format": format_name,
        "format_version": FORMAT_VERSION,
        "jaxchair_version": __version__,
        **body,
    }


# -- chunk files ------------------------------------------------------------------------


class ChunkRejected(Exception):
    """A chunk file that cannot be used; `reason` completes "chunk PATH ..." in a warning."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def fingerprint(document: Any) -> str:
    """sha256 of a JSON-able document in canonical form (sorted keys, no spaces)."""
    text = json.dumps(document, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def chunk_identity(
    run: str, controller: str, index: int, lo: int, hi: int, dtype: str, layout: str
) -> dict[str, Any]:
    """Everything that decides a chunk's numbers, and so whether a stored one can be used.

    Arguments:
    - `run`: `fingerprint` of the sweep's spec and chunk size.
    - `controller`, `index`, `lo`, `hi`: which chunk: scenarios `lo:hi` of `controller`.
    - `dtype`: the float type computed in (after JAX's x64 switch).
    - `layout`: the devices a chunk is sharded over, e.g. `"2 x cpu"`: another count
      compiles other vector code, which can move the last bit.

    The jaxchair, JAX and jaxlib versions are added: other code, other bits.
    """
    import jax
    import jaxlib

    from jaxchair._version import __version__

    return {
        "format": FORMAT_VERSION,
        "run": run,
        "dtype": dtype,
        "jaxchair": __version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "layout": layout,
        "controller": controller,
        "index": int(index),
        "lo": int(lo),
        "hi": int(hi),
    }


def checksum(identity_text: str, arrays: Mapping[str, np.ndarray]) -> str:
    """sha256 over the identity and every array (name, dtype, shape, bytes), names sorted."""
    digest = hashlib.sha256(identity_text.encode("utf-8"))
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"\0{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def write_checked_npz(path: Path, text: str, arrays: Mapping[str, np.ndarray]) -> None:
    """Write plain `arrays` with their identity `text` (JSON) and its checksum as strings,
    atomically: the file format of chunks and of tune's checkpoints."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(
            tmp,
            **{IDENTITY: np.asarray(text), CHECKSUM: np.asarray(checksum(text, arrays))},
            **arrays,
        )


def checked_identity(
    text: str, stored_sum: str, arrays: Mapping[str, np.ndarray], rejected: type[Exception]
) -> dict[str, Any]:
    """The identity document of a `write_checked_npz` file whose checksum matches its
    `arrays`; else `rejected` saying how the file is damaged."""
    if stored_sum != checksum(text, arrays):
        raise rejected("is damaged (its checksum does not match its contents)")
    try:
        stored = json.loads(text)
    except (ValueError, RecursionError):
        raise rejected("is damaged (its identity is not JSON)") from None
    if not isinstance(stored, dict):
        raise rejected("is damaged (its identity is not a JSON object)")
    return stored


def write_chunk(path: Path, arrays: Mapping[str, np.ndarray], identity: Mapping[str, Any]) -> None:
    """Write a chunk file (plain arrays, its identity and checksum as strings), atomically."""
    write_checked_npz(path, json.dumps(dict(identity), sort_keys=True), arrays)


def _mismatch(key: str, stored: Mapping[str, Any], expected: Mapping[str, Any]) -> str:
    got, want = stored.get(key), expected[key]
    if key in ("controller", "index", "lo", "hi"):

        def which(i: Mapping[str, Any]) -> str:
            return f"{i.get('controller')}-{i.get('index')} (scenarios {i.get('lo')}:{i.get('hi')})"

        return f"is chunk {which(stored)} of this sweep, not {which(expected)}"
    if key == "layout":
        return f"was computed on {got}, this run shards over {want}"
    if key in ("jaxchair", "jax", "jaxlib"):
        return f"was computed by {key} {got}, this run uses {want}"
    if key == "dtype":
        return f"holds {got} numbers, this run computes {want}"
    return "belongs to another sweep"


def read_chunk(
    path: Path,
    identity: Mapping[str, Any],
    arrays: Mapping[str, tuple[tuple[int, ...], tuple[Any, ...]]],
    ignore: tuple[str, ...] = (),
) -> dict[str, np.ndarray] | None:
    """The arrays of a chunk file, None if it does not exist; `ChunkRejected` if it cannot be
    read, is damaged (arrays, shapes, dtypes, checksum) or is not the chunk `identity` names.

    Arguments:
    - `path`: the file.
    - `identity`: what `chunk_identity` gives for the chunk wanted.
    - `arrays`: name -> (shape, allowed dtypes) of every array it must hold, and no others.
    - `ignore`: identity keys not compared (`layout` for chunks other processes computed).
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            names = set(data.files)
            if IDENTITY not in names:
                raise ChunkRejected("has no identity (written by an older jaxchair)")
            if names != {IDENTITY, CHECKSUM, *arrays}:
                raise ChunkRejected("is damaged (it holds other arrays than a chunk)")
            loaded = {name: data[name] for name in arrays}
            text, stored_sum = data[IDENTITY], data[CHECKSUM]
    except FileNotFoundError:
        return None
    # Any failure to parse is a damaged file: zip (bad CRC, truncated, an unknown compression
    # method after a bit flip), npy header, or a missing array.
    except (
        zipfile.BadZipFile,
        EOFError,
        OSError,
        ValueError,
        KeyError,
        NotImplementedError,
        struct.error,
    ) as exc:
        if isinstance(exc, OSError) and exc.errno in (errno.EACCES, errno.EISDIR):
            raise ChunkRejected(f"cannot be read ({exc.strerror})") from None
        why = " ".join(str(exc).split())[:80] or type(exc).__name__
        raise ChunkRejected(f"is damaged ({type(exc).__name__}: {why})") from None
    for name, (shape, dtypes) in arrays.items():
        a = loaded[name]
        if a.shape != tuple(shape) or not any(a.dtype == np.dtype(d) for d in dtypes):
            raise ChunkRejected(f"is damaged ({name} is {a.dtype}{list(a.shape)})")
    if text.shape != () or text.dtype.kind != "U" or stored_sum.shape != ():
        raise ChunkRejected("is damaged (its identity is not a string)")
    stored = checked_identity(str(text), str(stored_sum), loaded, ChunkRejected)
    if stored.get("format") != identity["format"]:
        raise ChunkRejected(f"has chunk format {stored.get('format')!r}, not {identity['format']}")
    for key in IDENTITY_KEYS:
        if key not in ignore and stored.get(key) != identity[key]:
            raise ChunkRejected(_mismatch(key, stored, identity))
    if set(stored) != set(IDENTITY_KEYS):
        raise ChunkRejected("belongs to another sweep")
    return loaded


# -- the folders of each command ---------------------------------------------------------

CHUNK_DIGITS = 6


def chunk_name(controller: str, index: int) -> str:
    """`qsmc-000003.npz`: chunk `index` of `controller`."""
    return f"{controller}-{index:0{CHUNK_DIGITS}d}.npz"


def _is_chunk_name(name: str) -> bool:
    from jaxchair.control import CONTROLLERS

    controller, dash, rest = name.rpartition("-")
    digits = rest.removesuffix(".npz")
    return (
        bool(dash)
        and controller in CONTROLLERS
        and rest.endswith(".npz")
        and len(digits) >= CHUNK_DIGITS
        and digits.isascii()
        and digits.isdigit()
    )


def sweep_inventory() -> Inventory:
    """A sweep folder: `run.json`, `sweep.nc`, `chunks/CONTROLLER-NNNNNN.npz` and the
    pictures and summary `write_sweep_figures` (and so `jaxchair plot`) writes."""
    from jaxchair.plotting import SWEEP_METRIC_MAPS

    maps = {f"map_{metric}.png" for metric in SWEEP_METRIC_MAPS}
    return Inventory(
        "sweep",
        frozenset({"run.json", "sweep.nc", "stability_map.png", "summary.txt", *maps}),
        folders={"chunks": Inventory("sweep", patterns=(_is_chunk_name,))},
    )


HELDOUT_LABELS = ("paper", "tuned", "baseline")


def tune_inventory() -> Inventory:
    """A `jaxchair tune` folder (`run_tune_job`): its JSON files, report, pictures and the
    held-out sweeps `heldout/{paper,tuned,baseline}/`."""
    files = {
        "job.json",
        "gains.json",
        "history.json",
        "baseline_gains.json",
        "baseline_history.json",
        "checkpoint.npz",
        "baseline_checkpoint.npz",
        "summary.json",
        "report.md",
        "heldout_maps.png",
        "objective.png",
    }
    heldout = Inventory("tuning run", folders=dict.fromkeys(HELDOUT_LABELS, sweep_inventory()))
    return Inventory("tuning run", frozenset(files), folders={"heldout": heldout})


def boundary_inventory() -> Inventory:
    """A `jaxchair boundary` folder: `boundary.nc` and `boundary_map.png`."""
    return Inventory("boundary", frozenset({"boundary.nc", "boundary_map.png"}))


PLOT_RECORD = "plot.json"
"""What `jaxchair plot` wrote in a folder that is not a sweep's: each file's checksums."""


def plot_inventory() -> Inventory:
    """A `jaxchair plot --out` folder that is not the sweep's own: the pictures and summary
    `write_sweep_figures` writes, and `plot.json`, the record of what plot wrote there."""
    from jaxchair.plotting import SWEEP_FIGURE_FILES

    return Inventory("plot", frozenset({*SWEEP_FIGURE_FILES, PLOT_RECORD}))
