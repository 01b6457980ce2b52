"""The durable-folder names under their former module path, for callers not yet moved.

The code lives by concern in `_atomic` (files written whole, the lock), `_folders`
(inventories, run files, fingerprints) and `_chunks` (the chunk format), all exported from
`jaxchair.io`. The per-command inventories live with their commands
(`jaxchair.studies.sweep`, `.boundary`); they resolve here lazily only so that code written
against the old path keeps working until it imports them from there.
"""

from __future__ import annotations

import importlib
from typing import Any

from jaxchair.io._atomic import (
    LOCK_FILE,
    WARNING_LIMIT,
    WRITE_PROBE_PREFIX,
    FolderError,
    FolderLock,
    TargetError,
    atomic_path,
    probe_lock,
    target_kind,
    temp_path,
    temp_target,
    warn,
    warn_all,
)
from jaxchair.io._chunks import (
    CHECKSUM,
    CHUNK_DIGITS,
    IDENTITY,
    IDENTITY_KEYS,
    ChunkRejected,
    checked_identity,
    checksum,
    chunk_identity,
    chunk_name,
    chunk_pattern,
    read_chunk,
    write_checked_npz,
    write_chunk,
)
from jaxchair.io._folders import (
    FORMAT_VERSION,
    MAX_RUN_FILE_BYTES,
    Contents,
    Inventory,
    check_folder,
    clean,
    damaged,
    fingerprint,
    read_json_file,
    read_run_file,
    run_file_body,
    scan,
)

_MOVED = {
    "sweep_inventory": "jaxchair.studies.sweep",
    "plot_inventory": "jaxchair.studies.sweep",
    "PLOT_RECORD": "jaxchair.studies.sweep",
    "tune_inventory": "jaxchair.studies.sweep",
    "HELDOUT_LABELS": "jaxchair.studies.sweep",
    "boundary_inventory": "jaxchair.studies.boundary",
}


def __getattr__(name: str) -> Any:
    # Resolved on first use, never at import: io must not import the studies above it.
    if name in _MOVED:
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "CHECKSUM",
    "CHUNK_DIGITS",
    "FORMAT_VERSION",
    "IDENTITY",
    "IDENTITY_KEYS",
    "LOCK_FILE",
    "MAX_RUN_FILE_BYTES",
    "WARNING_LIMIT",
    "WRITE_PROBE_PREFIX",
    "ChunkRejected",
    "Contents",
    "FolderError",
    "FolderLock",
    "Inventory",
    "TargetError",
    "atomic_path",
    "check_folder",
    "checked_identity",
    "checksum",
    "chunk_identity",
    "chunk_name",
    "chunk_pattern",
    "clean",
    "damaged",
    "fingerprint",
    "probe_lock",
    "read_chunk",
    "read_json_file",
    "read_run_file",
    "run_file_body",
    "scan",
    "target_kind",
    "temp_path",
    "temp_target",
    "warn",
    "warn_all",
    "write_checked_npz",
    "write_chunk",
]
