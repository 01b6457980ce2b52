"""Chunk files: plain arrays that know whose they are, with a checksum.

A chunk file carries its identity (which run, controller, scenarios and numerics made it)
and a checksum of its arrays; `read_chunk` rejects, with a reason for a one-line warning,
any chunk that is damaged or not the one asked for. tune's checkpoints share the format
(`write_checked_npz`, `checked_identity`).
"""

from __future__ import annotations

import errno
import hashlib
import json
import struct
import zipfile
from collections.abc import Callable, Collection, Mapping
from pathlib import Path
from typing import Any

import jax
import jaxlib
import numpy as np

from jaxchair._version import __version__
from jaxchair.io._atomic import atomic_path
from jaxchair.io._folders import FORMAT_VERSION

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
CHUNK_DIGITS = 6


class ChunkRejected(Exception):
    """A chunk file that cannot be used; `reason` completes "chunk PATH ..." in a warning."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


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


def chunk_name(controller: str, index: int) -> str:
    """`qsmc-000003.npz`: chunk `index` of `controller`."""
    return f"{controller}-{index:0{CHUNK_DIGITS}d}.npz"


def chunk_pattern(controllers: Collection[str]) -> Callable[[str], bool]:
    """A predicate on file names: `CONTROLLER-NNNNNN.npz` (`chunk_name`) for one of
    `controllers`, the names the command that owns the folder knows."""
    known = frozenset(controllers)

    def is_chunk_name(name: str) -> bool:
        controller, dash, rest = name.rpartition("-")
        digits = rest.removesuffix(".npz")
        return (
            bool(dash)
            and controller in known
            and rest.endswith(".npz")
            and len(digits) >= CHUNK_DIGITS
            and digits.isascii()
            and digits.isdigit()
        )

    return is_chunk_name
