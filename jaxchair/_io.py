"""Files jaxchair reads and writes: gains JSON, metrics JSON, trajectory NPZ.

Nothing here unpickles: NPZ files are written from plain arrays and read with
`allow_pickle=False`; JSON holds NaN as `null`.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ._controllers import Controller
from ._pytree import as_dict
from ._validate import loads_json, numbers, string, table


def to_jsonable(value: Any) -> Any:
    """Plain JSON types; non-finite floats become `null` (strict JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) or (hasattr(value, "shape") and value.shape == ()):
        f = float(value)
        return f if math.isfinite(f) else None
    if hasattr(value, "tolist"):
        return to_jsonable(value.tolist())
    return value


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write `text` to `path` via a temporary file and a rename (no half-written files)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: str | os.PathLike, data: Any) -> None:
    """Write `data` as indented strict JSON, atomically."""
    atomic_write_text(path, json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")


def read_document(path: str | os.PathLike, what: str, parse: Any, error: Any) -> Any:
    """Read and parse a text file; `ValueError` naming the file if absent or malformed.

    Arguments:
    - `path`: the file.
    - `what`: what it is, for messages ("gains file", "spec file").
    - `parse`: text -> document (`loads_json`, `loads_toml`).
    - `error`: the exception type(s) `parse` raises on malformed text, besides
      `ValueError` (which covers JSON's decode errors and the nesting limits).
    """
    try:
        return parse(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{what} {str(path)!r} does not exist") from None
    except IsADirectoryError:
        raise ValueError(f"{what} {str(path)!r} is a folder, not a file") from None
    except (OSError, ValueError, RecursionError, error) as exc:
        raise ValueError(f"{what} {str(path)!r} is not readable: {exc}") from None


def gains_to_dict(gains: Any) -> dict[str, float]:
    return {k: float(v) for k, v in as_dict(gains).items()}


def save_gains(path: str | os.PathLike, controller: Controller, gains: Any) -> None:
    """Write a gains file: `{"controller": "qsmc", "gains": {"c1": 1.0, ...}}` (SPEC)."""
    write_json(path, {"controller": controller.name, "gains": gains_to_dict(gains)})


def read_gains_file(path: str | os.PathLike) -> tuple[Controller, Any]:
    """Read a gains file: the controller it names and its gains (missing ones: the paper's).

    Raises `ValueError` (naming the file) for unreadable JSON, a missing or unknown
    controller, unknown gain names or non-numeric values.
    """
    data = read_document(path, "gains file", loads_json, ValueError)
    try:
        return parse_gains_document(data)
    except ValueError as exc:
        raise ValueError(f"gains file {str(path)!r}: {exc}") from None


def parse_gains_document(data: Any) -> tuple[Controller, Any]:
    """`{"controller": NAME, "gains": {...}}` -> (controller, validated gains).

    Strict: a table with exactly those keys, gains that are numbers (not booleans or
    strings) and names the controller knows. Missing gains take the paper's values.
    """
    from ._controllers import get_controller

    data = table("gains document", data, known=("controller", "gains"))
    for key in ("controller", "gains"):
        if key not in data:
            raise ValueError(
                f'names no {key} (expected {{"controller": NAME, "gains": {{NAME: NUMBER}}}})'
            )
    controller = get_controller(string("controller", data["controller"]))
    values = numbers("gains", data["gains"])
    return controller, controller.make_gains(**values)


def load_gains(path: str | os.PathLike, controller: Controller) -> Any:
    """Gains for `controller` from a gains file; refuses a file written for another one."""
    found, gains = read_gains_file(path)
    if found.name != controller.name:
        raise ValueError(
            f"gains file {str(path)!r} is for controller {found.name!r}, not {controller.name!r}"
        )
    return gains


def save_trajectory_npz(
    path: str | os.PathLike, trajectory: dict, final_state: Any, info: dict[str, str]
) -> None:
    """Write a recorded trajectory (plain arrays, no pickles) plus `q_final`, `dq_final`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.asarray(v) for k, v in trajectory.items()}
    arrays["q_final"] = np.asarray(final_state.q)
    arrays["dq_final"] = np.asarray(final_state.dq)
    for key, value in info.items():
        arrays[key] = np.asarray(str(value))
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".npz")
    os.close(fd)
    try:
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_trajectory_npz(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a trajectory written by `save_trajectory_npz` (never unpickles)."""
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def check_writable(path: str | os.PathLike, what: str, *, folder: bool) -> None:
    """Refuse, before any compute, an output path that cannot be written.

    Arguments:
    - `path`: the file or folder to be written (it may not exist yet).
    - `what`: how the user named it, for the message (e.g. `"--out"`).
    - `folder`: whether `path` is a folder (else a file).

    Creates nothing: the nearest existing ancestor must be a folder in which a file can
    really be created (a temporary one, removed at once), which also catches read-only
    mounts and pseudo file systems like `/proc` that permission bits do not show.
    """
    path = Path(path)
    if path.exists():
        if folder and not path.is_dir():
            raise ValueError(f"{what} {str(path)!r} exists and is not a folder")
        if not folder and path.is_dir():
            raise ValueError(f"{what} {str(path)!r} is a folder, expected a file")
    probe = path if folder and path.is_dir() else path.parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{what} {str(path)!r}: {str(probe)!r} is not a folder")
    try:
        fd, tmp = tempfile.mkstemp(dir=probe, prefix=".jaxchair-probe-")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ValueError(
            f"{what} {str(path)!r} cannot be written ({str(probe)!r}: {reason})"
        ) from None
