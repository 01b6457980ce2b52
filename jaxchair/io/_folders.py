"""Result folders: what one may hold (inventories), its run file, and a run's fingerprint.

- **Only our files**: each command's `Inventory` names every file it writes (the command
  owns its inventory and passes it in); a folder holding anything else is refused, and
  `clean` deletes only what the inventory names.
- **Run files are input**: `read_run_file` validates `run.json` like user input, so a
  damaged or hostile file is a one-line `FolderError`, never a traceback.
- **Runs know what they are**: `fingerprint` names a run by its spec, canonically.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from jaxchair._validate import loads_json
from jaxchair._version import __version__
from jaxchair.io._atomic import LOCK_FILE, WRITE_PROBE_PREFIX, FolderError, temp_target

FORMAT_VERSION = 1
"""Version of the run files and chunk files written here (`format_version`)."""
MAX_RUN_FILE_BYTES = 16 * 2**20
"""Run files are a few KiB; a larger one is not ours (and is not read into memory)."""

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
    return {
        "format": format_name,
        "format_version": FORMAT_VERSION,
        "jaxchair_version": __version__,
        **body,
    }


def fingerprint(document: Any) -> str:
    """sha256 of a JSON-able document in canonical form (sorted keys, no spaces)."""
    text = json.dumps(document, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()
