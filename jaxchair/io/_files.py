"""Files jaxchair reads and writes: gains JSON (policy files: `_policy`), metrics JSON,
trajectory NPZ or NetCDF.

Nothing here unpickles: NPZ files are written from plain arrays and read with
`allow_pickle=False`; JSON holds NaN as `null`.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from jaxchair._pytree import as_dict
from jaxchair._validate import MAX_DOCUMENT_BYTES, loads_json, numbers, string, table
from jaxchair.control import Controller, get_controller, is_policy, network_arrays
from jaxchair.io._atomic import TargetError, atomic_path, target_kind
from jaxchair.io._cf import encode, flag_attrs, global_attrs
from jaxchair.io._policy import (
    POLICY_FORMAT,
    parse_policy_document,
    policy_document,
    policy_record,
)
from jaxchair.io._space import named_write_errors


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
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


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
        # Read one byte past the limit, never more: /dev/zero or a huge file is refused,
        # not loaded into memory.
        with open(path, "rb") as fh:
            data = fh.read(MAX_DOCUMENT_BYTES + 1)
        if len(data) > MAX_DOCUMENT_BYTES:
            raise ValueError(f"larger than {MAX_DOCUMENT_BYTES // 2**20} MiB")
        return parse(data.decode("utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{what} {str(path)!r} does not exist") from None
    except IsADirectoryError:
        raise ValueError(f"{what} {str(path)!r} is a folder, not a file") from None
    except (OSError, ValueError, RecursionError, error) as exc:
        raise ValueError(f"{what} {str(path)!r} is not readable: {exc}") from None


def gains_to_dict(gains: Any) -> dict[str, Any]:
    """A gains pytree as `{name: float}`, the `gains` table of a gains file; a policy's
    `network` as `{array name: nested lists}` (`jaxchair.control.network_arrays`), the
    form a sweep spec's gains hold it in."""
    if is_policy(gains):
        values = {k: v for k, v in as_dict(gains).items() if k != "network"}
        network = {k: np.asarray(v).tolist() for k, v in network_arrays(gains.network).items()}
        return {**{k: float(v) for k, v in values.items()}, "network": network}
    return {k: float(v) for k, v in as_dict(gains).items()}


def gains_record(gains: Any) -> dict[str, Any]:
    """Gains as a run's record (metrics JSON) holds them: `gains_to_dict`, but a policy's
    network by its hidden widths, size and checksum (`policy_record`), not its numbers."""
    return policy_record(gains) if is_policy(gains) else gains_to_dict(gains)


def save_gains(path: str | os.PathLike, controller: Controller, gains: Any) -> None:
    """Write a gains file: `{"controller": "qsmc", "gains": {"c1": 1.0, ...}}` (SPEC); for a
    policy controller, a policy file (`jaxchair.io._policy`: format tag, architecture,
    base gains, the network's arrays and their checksum)."""
    if is_policy(controller):
        write_json(path, policy_document(controller, gains))
        return
    write_json(path, {"controller": controller.name, "gains": gains_to_dict(gains)})


def read_gains_file(path: str | os.PathLike) -> tuple[Controller, Any]:
    """Read a gains file or a policy file: the controller it names and its gains (missing
    gains: the paper's).

    Raises `ValueError` (naming the file) for unreadable JSON, a missing or unknown
    controller, unknown gain names or non-numeric values, and whatever
    `parse_gains_document` refuses in a policy file.
    """
    data = read_document(path, "gains file", loads_json, ValueError)
    try:
        return parse_gains_document(data)
    except ValueError as exc:
        raise ValueError(f"gains file {str(path)!r}: {exc}") from None


def parse_gains_document(data: Any) -> tuple[Controller, Any]:
    """`{"controller": NAME, "gains": {...}}` -> (controller, validated gains); a document
    with a `format` tag is a policy file (`jaxchair.io._policy.parse_policy_document`).

    Strict: a table with exactly those keys, gains that are numbers (not booleans or
    strings) and names the controller knows. Missing gains take the paper's values. A
    policy controller's gains come only in a policy file (its network is not optional).
    """
    if isinstance(data, dict) and "format" in data:
        return parse_policy_document(data)
    data = table("gains document", data, known=("controller", "gains"))
    for key in ("controller", "gains"):
        if key not in data:
            raise ValueError(
                f'names no {key} (expected {{"controller": NAME, "gains": {{NAME: NUMBER}}}})'
            )
    controller = get_controller(string("controller", data["controller"]))
    if is_policy(controller):
        raise ValueError(
            f"controller {controller.name!r} is a policy: its file is a policy file "
            f'({{"format": "{POLICY_FORMAT}", ...}}, written by save_gains), not a gains table'
        )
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
    with atomic_path(path, suffix=".npz") as tmp:  # np.savez wants the .npz ending
        np.savez_compressed(tmp, **arrays)


TRAJECTORY_SUFFIXES = (".npz", ".nc")
"""The trajectory formats `jaxchair simulate --out` writes, chosen by the file's suffix."""
STATE_NAMES = ("theta_b", "theta_w", "theta_p")
_STATE_LONG_NAMES = {
    "theta_b": "body pitch θ_b",
    "theta_w": "wheel angle θ_w",
    "theta_p": "pendulum angle θ_p, relative to the body",
}
_RATE_LONG_NAMES = {
    "theta_b": "body pitch rate θ̇_b",
    "theta_w": "wheel speed θ̇_w",
    "theta_p": "pendulum rate θ̇_p, relative to the body",
}
TIME = "t"
"""The time dimension (and coordinate) of a trajectory file."""
_INPUTS = ("w", "p")
_INPUT_LONG_NAMES = {"w": "wheel", "p": "pendulum"}
TRAJECTORY_DIAGNOSTICS: dict[str, dict[str, str]] = {
    "sigma1": {"units": "rad/s", "long_name": "sliding surface σ1 = c1 e1 + e2 (body pitch)"},
    "sigma2": {"units": "rad/s", "long_name": "sliding surface σ2 = c2 e3 + e4 (wheel)"},
    "sigma_s": {"units": "rad/s", "long_name": "HSMC second-layer surface σ_s = α σ1 + β σ2"},
    "decoupling_det": {"units": "kg-2 m-4", "long_name": "det of QSMC's decoupling matrix"},
    "cost_to_go": {
        "units": "s",
        "long_name": "LQR cost-to-go x̃ᵀ P x̃ (the remaining ∫ x̃ᵀ Q x̃ + uᵀ R u dt)",
    },
    "speed_integral": {"units": "rad", "long_name": "LQI integral z of the wheel-speed error"},
    "residual_w": {"units": "N m", "long_name": "policy's residual wheel torque"},
    "residual_p": {"units": "N m", "long_name": "policy's residual pendulum torque"},
}
"""CF attributes of the controllers' diagnostics in a trajectory file."""


def trajectory_dataset(trajectory: dict, final_state: Any, info: dict[str, str]) -> Any:
    """A recorded trajectory as a CF-1.10 xarray Dataset (`save_trajectory_netcdf`).

    One time dimension `t` (the sample instants t_k = k dt, in s); each column of `q`, `dq`,
    `tau`, `power` (and `tau_cmd`, `q_meas`, `dq_meas` where present) a named variable
    (`theta_b`, `dtheta_b`, `tau_w`, `power_w`, `tau_cmd_w`, `theta_b_measured`, ...) with
    units; the controller's diagnostics; `alive` as a CF flag; the final state as scalar
    variables `final_theta_b`, `final_dtheta_b`, ...; `info` (model, controller, run) as
    global attributes. The values are the trajectory's own arrays, not recomputed.
    """
    import xarray as xr  # heavy, and needed only when a trajectory is written

    arrays = {k: np.asarray(v) for k, v in trajectory.items()}
    t = arrays.pop("t")
    data: dict[str, Any] = {}

    def columns(key: str, names: tuple[str, ...], fmt: str, attrs: Any) -> None:
        values = arrays.pop(key, None)
        if values is None:
            return
        if values.ndim != 2 or values.shape[1] > len(names):
            raise ValueError(f"trajectory {key!r} has shape {values.shape}")
        for i in range(values.shape[1]):
            data[fmt.format(names[i])] = (TIME, values[:, i], attrs(names[i]))

    def state(units: str, long_names: dict[str, str], extra: str = "") -> Any:
        return lambda n: {"units": units, "long_name": long_names[n] + extra}

    def inputs(units: str, what: str) -> Any:
        return lambda n: {"units": units, "long_name": f"{_INPUT_LONG_NAMES[n]} {what}"}

    columns("q", STATE_NAMES, "{}", state("rad", _STATE_LONG_NAMES))
    columns("dq", STATE_NAMES, "d{}", state("rad/s", _RATE_LONG_NAMES))
    columns("tau", _INPUTS, "tau_{}", inputs("N m", "torque applied to the plant"))
    columns("power", _INPUTS, "power_{}", inputs("W", "power P = τ θ̇"))
    columns("tau_cmd", _INPUTS, "tau_cmd_{}", inputs("N m", "torque the controller commanded"))
    measured = ", as the controller measured it"
    columns("q_meas", STATE_NAMES, "{}_measured", state("rad", _STATE_LONG_NAMES, measured))
    columns("dq_meas", STATE_NAMES, "d{}_measured", state("rad/s", _RATE_LONG_NAMES, measured))
    alive = arrays.pop("alive", None)
    if alive is not None:
        data["alive"] = (
            TIME,
            alive,
            flag_attrs("alive: not fallen before this sample instant", "fallen alive"),
        )
    for key, values in arrays.items():  # the controller's diagnostics
        attrs = TRAJECTORY_DIAGNOSTICS.get(key, {"long_name": key})
        data[key] = (TIME, values, dict(attrs))
    q, dq = np.asarray(final_state.q), np.asarray(final_state.dq)
    for i in range(q.shape[-1]):
        name = STATE_NAMES[i]
        data[f"final_{name}"] = ((), q[i], state("rad", _STATE_LONG_NAMES, ", at T")(name))
        data[f"final_d{name}"] = ((), dq[i], state("rad/s", _RATE_LONG_NAMES, ", at T")(name))
    # `t`, not `time`: CF takes a coordinate named `time` for calendar time, which needs
    # units "s since <date>"; a run's time is elapsed time, so plain "s" under another name.
    time_attrs = {"units": "s", "long_name": "time since the start of the run, t_k = k dt"}
    ds = xr.Dataset(data, coords={TIME: (TIME, t, time_attrs)})
    created = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    ds.attrs.update(global_attrs("jaxchair simulate trajectory", created, "simulate"))
    ds.attrs.update({k: str(v) for k, v in info.items()})
    return ds


def save_trajectory_netcdf(
    path: str | os.PathLike, trajectory: dict, final_state: Any, info: dict[str, str]
) -> None:
    """Write a recorded trajectory as CF-1.10 NetCDF-4 (`trajectory_dataset`), atomically:
    for readers outside Python (MATLAB's `ncread`, Julia's NCDatasets)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ds, encoding = encode(trajectory_dataset(trajectory, final_state, info))
    with atomic_path(path) as tmp, named_write_errors(path, ds.nbytes):
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)  # hides ENOSPC and EFBIG


def save_trajectory(
    path: str | os.PathLike, trajectory: dict, final_state: Any, info: dict[str, str]
) -> None:
    """Write a trajectory as `.npz` or `.nc`, by `path`'s suffix (`TRAJECTORY_SUFFIXES`)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".nc":
        save_trajectory_netcdf(path, trajectory, final_state, info)
    elif suffix == ".npz":
        save_trajectory_npz(path, trajectory, final_state, info)
    else:
        raise ValueError(f"a trajectory file ends in .npz or .nc, not {str(path)!r}")


def load_trajectory_npz(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a trajectory written by `save_trajectory_npz` (never unpickles)."""
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


NAME_ROOM = 17
"""Bytes a temporary name adds to a file's own (`.NAME.PID.tmp.npz`, `temp_path`)."""
FOLDER_ROOM = 64
"""Bytes of the longest path jaxchair writes inside an output folder (a held-out chunk's
temporary name, `heldout/baseline/chunks/.lqr_cm-000000.npz.PID.tmp.npz`, is 58)."""


def _limits(path: str) -> tuple[int, int]:
    """NAME_MAX and PATH_MAX of the file system holding `path`'s nearest existing ancestor
    (255 and 4096, Linux's, where it does not say)."""
    probe = os.path.dirname(path)
    while True:
        try:
            name_max = os.pathconf(probe, "PC_NAME_MAX")
            path_max = os.pathconf(probe, "PC_PATH_MAX")
            return (name_max if name_max > 0 else 255), (path_max if path_max > 0 else 4096)
        except (OSError, ValueError):
            parent = os.path.dirname(probe)
            if parent == probe:
                return 255, 4096
            probe = parent


def _short(name: str, limit: int = 40) -> str:
    return repr(name if len(name) <= limit else name[:limit] + "…")


def check_path_name(path: str | os.PathLike, what: str, *, folder: bool) -> None:
    """Refuse a path no file can be written at, whatever the permissions: not UTF-8 text,
    a NUL byte, a name longer than the file system's NAME_MAX or a path longer than its
    PATH_MAX, counting the room jaxchair's own names need (`NAME_ROOM`, `FOLDER_ROOM`).

    Arguments:
    - `path`, `what`, `folder`: as `check_writable`.

    The kernel would refuse these only at the first write, after the compute (and a
    `--resume` would fail the same way every time). UTF-8 because jaxchair writes paths
    into its results (NetCDF attributes, JSON) and prints them; a name that is not, given
    by its raw bytes, cannot be stored there.
    """
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if "\0" in text:
        raise ValueError(f"{what} {text!r} contains a NUL character")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError(
            f"{what} {text!r} is not valid UTF-8 (jaxchair stores and prints the paths it "
            "writes as UTF-8 text); rename it"
        ) from None
    absolute = os.path.abspath(text)
    name_max, path_max = _limits(absolute)
    parts = [p for p in absolute.split("/") if p]
    for i, part in enumerate(parts):
        size = len(part.encode("utf-8"))
        limit = name_max - NAME_ROOM if (i == len(parts) - 1 and not folder) else name_max
        if size > limit:
            raise ValueError(
                f"{what}: the name {_short(part)} is {size} bytes long; this file system "
                f"takes at most {limit} bytes per name"
                + (
                    ""
                    if limit == name_max
                    else f" here (NAME_MAX {name_max}, less room "
                    "for the temporary name the file is written under)"
                )
            )
    size = len(absolute.encode("utf-8"))
    room = FOLDER_ROOM if folder else NAME_ROOM
    if size + room >= path_max:
        raise ValueError(
            f"{what} {_short(text)}: its absolute path is {size} bytes long; this file "
            f"system takes paths of up to {path_max - 1} bytes, and jaxchair needs "
            f"{room} more for the names it writes {'inside' if folder else 'beside'} it"
        )


def check_writable(path: str | os.PathLike, what: str, *, folder: bool) -> None:
    """Refuse, before any compute, an output path that cannot be written.

    Arguments:
    - `path`: the file or folder to be written (it may not exist yet).
    - `what`: how the user named it, for the message (e.g. `"--out"`).
    - `folder`: whether `path` is a folder (else a file).

    Creates nothing. The name must be one a file system takes (`check_path_name`); a file
    must be one `atomic_path` writes (`target_kind`: not a link, a folder or a block
    device; a stream such as `/dev/null` or a FIFO is written in place and needs only
    write permission); and otherwise the nearest existing ancestor must be a folder in
    which a file can really be created (a temporary one, removed at once), which also
    catches read-only mounts and pseudo file systems like `/proc` that permission bits do
    not show.
    """
    check_path_name(path, what, folder=folder)
    path = Path(path)
    try:
        _check_writable(path, what, folder)
    except TargetError as exc:
        raise ValueError(f"{what} {exc}") from None
    except OSError as exc:  # e.g. a parent folder that cannot be searched
        reason = exc.strerror or type(exc).__name__
        raise ValueError(f"{what} {str(path)!r} cannot be examined ({reason})") from None


def _check_writable(path: Path, what: str, folder: bool) -> None:
    if path.exists():
        if folder and not path.is_dir():
            raise ValueError(f"{what} {str(path)!r} exists and is not a folder")
        if not folder and path.is_dir():
            raise ValueError(f"{what} {str(path)!r} is a folder, expected a file")
    if not folder and target_kind(path) == "stream":
        if not os.access(path, os.W_OK):
            raise ValueError(f"{what} {str(path)!r} cannot be written (Permission denied)")
        return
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
