"""Policy files: a trained policy (`jaxchair.control.policy`) as strict JSON, never a pickle.

    {"format": "jaxchair-policy", "version": 1, "controller": "policy_pm",
     "options": {"base": "lqi_pm", "features": [...], "feature_scale": [...],
                 "residual_scale": [...], "activation": "tanh", "hidden": [32, 32]},
     "gains": {"q_theta_b": 5.0, ...}, "dtype": "float64",
     "params": {"layers.0.weight": [[...], ...], "layers.0.bias": [...], ...},
     "sha256": "..."}

`gains` are the base law's weights; `params` the network's arrays, each float written as
Python's shortest repr of its float64 value (exact, for float32 arrays too: `dtype` says
which to rebuild); `sha256` the checksum of the params (`params_checksum`). `options` must
be this jaxchair's for the controller (`jaxchair.control.policy_options`), so that a file
written for another architecture is refused rather than misread. `read_gains_file`
dispatches here on the `format` tag.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from jaxchair._pytree import as_dict
from jaxchair._validate import integer, numbers, string, table
from jaxchair.control import Controller, get_controller, is_policy, network_arrays, policy_options

POLICY_FORMAT = "jaxchair-policy"
"""The `format` tag of a policy file."""
POLICY_VERSION = 1
"""The policy file version this jaxchair writes and reads."""
POLICY_KEYS = (
    "format",
    "version",
    "controller",
    "options",
    "gains",
    "dtype",
    "params",
    "sha256",
)
"""The keys of a policy document, all required."""
POLICY_DTYPES = ("float32", "float64")
_MAX_NDIM = 2  # weights are matrices, biases vectors


def params_checksum(arrays: dict[str, Any]) -> str:
    """SHA-256 (hex) of a network's arrays: per name in sorted order, the name, the shape
    and the little-endian float64 bytes of the values (exact for float32 too), so that it
    does not depend on how the JSON was formatted."""
    digest = hashlib.sha256()
    for name in sorted(arrays):
        array = np.asarray(arrays[name], dtype=np.float64)
        digest.update(name.encode("utf-8") + b"\0")
        digest.update(repr(tuple(array.shape)).encode("ascii") + b"\0")
        digest.update(np.ascontiguousarray(array, dtype="<f8").tobytes())
    return digest.hexdigest()


def policy_document(controller: Controller, gains: Any) -> dict[str, Any]:
    """The policy file of `gains` for the policy `controller` (checked by reading it back:
    a network that is not finite, or traced or batched gains, are refused)."""
    from jaxchair.control.policy import hidden_sizes

    arrays = {k: np.asarray(v) for k, v in network_arrays(gains.network).items()}
    dtype = "float32" if all(a.dtype == np.float32 for a in arrays.values()) else "float64"
    doc = {
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "controller": controller.name,
        "options": {**policy_options(controller), "hidden": list(hidden_sizes(gains.network))},
        "gains": {n: float(getattr(gains, n)) for n in controller.gain_names if n != "network"},
        "dtype": dtype,
        "params": {k: a.astype(dtype).tolist() for k, a in arrays.items()},
        "sha256": params_checksum(arrays),
    }
    parse_policy_document(doc)
    return doc


def parse_policy_document(data: Any) -> tuple[Controller, Any]:
    """A policy document (see the module docstring) -> (controller, gains), strictly.

    Refused (`ValueError`, one line): a missing or unknown key, another format or version,
    a controller that is not a policy, options not this jaxchair's for it, hidden widths
    that are not the arrays', an array that is not a rectangular array of finite numbers
    of its `dtype`, a checksum that does not match, and whatever the gains refuse (unknown
    names, non-positive weights, shapes that do not chain from the features to the
    torques).
    """
    data = table("policy document", data, known=POLICY_KEYS)
    missing = [k for k in POLICY_KEYS if k not in data]
    if missing:
        raise ValueError(f"policy document: missing key(s) {', '.join(missing)}")
    fmt = string("format", data["format"])
    if fmt != POLICY_FORMAT:
        raise ValueError(f"format {fmt!r} is not {POLICY_FORMAT!r}")
    version = integer("version", data["version"])
    if version != POLICY_VERSION:
        raise ValueError(
            f"policy file version {version} is not supported (this jaxchair reads {POLICY_VERSION})"
        )
    controller = get_controller(string("controller", data["controller"]))
    if not is_policy(controller):
        raise ValueError(
            f"controller {controller.name!r} is not a policy (a policy file names a policy "
            "controller, e.g. policy_pm; a gains file holds other controllers' gains)"
        )
    dtype = np.dtype(string("dtype", data["dtype"], POLICY_DTYPES))
    params = table("params", data["params"])
    arrays = {name: _array(f"params.{name}", value, dtype) for name, value in params.items()}
    checksum = string("sha256", data["sha256"])
    if checksum != params_checksum(arrays):
        raise ValueError("sha256 does not match the params (the file was changed or damaged)")
    _check_options(controller, table("options", data["options"]), arrays)
    values = numbers("gains", data["gains"])
    if "network" in values:
        raise ValueError("gains: 'network' belongs in params")
    return controller, controller.make_gains(**values, network=arrays)


def _check_options(controller: Controller, options: dict[str, Any], arrays: dict) -> None:
    """The file's options against this jaxchair's for `controller`, hidden widths against
    the arrays' (each mismatch named)."""
    expected = {**policy_options(controller), "hidden": None}
    table("options", options, known=tuple(expected))
    for key, want in expected.items():
        if key not in options:
            raise ValueError(f"options: missing {key!r}")
        got = options[key]
        if key == "hidden":
            widths = _widths(arrays)
            if not (isinstance(got, list) and got == widths):
                raise ValueError(
                    f"options.hidden is {got!r}, but the params' hidden widths are {widths}"
                )
        elif got != want or type(got) is not type(want):
            raise ValueError(
                f"options.{key} is {got!r}; this jaxchair's {controller.name} has {want!r}"
            )


def _widths(arrays: dict[str, Any]) -> list[int]:
    """The hidden widths the arrays describe (their layers' output sizes but the last)."""
    rows = {}
    for name, array in arrays.items():
        parts = name.split(".")
        if len(parts) == 3 and parts[2] == "weight" and parts[1].isdigit() and np.ndim(array):
            rows[int(parts[1])] = int(np.shape(array)[0])
    return [rows[i] for i in sorted(rows)][:-1]


def _array(where: str, value: Any, dtype: np.dtype) -> np.ndarray:
    """Nested lists of finite numbers, rectangular, at most 2-D, each exactly a `dtype`
    value, as an array of `dtype`."""

    def walk(v: Any, depth: int) -> None:
        if isinstance(v, list):
            if depth >= _MAX_NDIM:
                raise ValueError(f"{where}: nested deeper than {_MAX_NDIM} levels")
            for item in v:
                walk(item, depth + 1)
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            kind = "null" if v is None else type(v).__name__
            raise ValueError(f"{where}: must hold numbers only, got {kind}")

    walk(value, 0)
    try:
        exact = np.array(value, dtype=np.float64)
    except (ValueError, OverflowError):
        raise ValueError(f"{where}: not a rectangular array of numbers") from None
    if exact.ndim == 0:
        raise ValueError(f"{where}: must be an array (a list), got a number")
    if not np.all(np.isfinite(exact)):
        raise ValueError(f"{where}: must be finite")
    cast = exact.astype(dtype)
    if not np.array_equal(cast.astype(np.float64), exact):
        raise ValueError(f"{where}: holds values that are not {dtype.name} numbers")
    return cast


def gains_table(where: str, value: Any) -> dict[str, Any]:
    """A table of gains as a spec stores it: name -> number, or, for a policy's `network`,
    name -> a table of arrays (nested lists of finite numbers, kept as nested tuples: plain,
    hashable and exact in JSON). Shapes are the controller's to check (`make_gains`)."""
    out: dict[str, Any] = {}
    for name, v in table(where, value).items():
        if isinstance(v, dict):
            out[name] = {
                k: _nested_tuples(_array(f"{where}.{name}.{k}", _lists(a), np.dtype(np.float64)))
                for k, a in table(f"{where}.{name}", v).items()
            }
        else:
            out.update(numbers(where, {name: v}))
    return out


def _lists(value: Any) -> Any:
    """Tuples and NumPy arrays as lists (a spec's nested tuples, a caller's arrays)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_lists(v) for v in value]
    return value


def _nested_tuples(array: np.ndarray) -> Any:
    if array.ndim == 1:
        return tuple(float(v) for v in array)
    return tuple(_nested_tuples(row) for row in array)


def policy_record(gains: Any) -> dict[str, Any]:
    """A policy's gains for a run's record (metrics JSON): the base weights, and the
    network by its shape and checksum rather than its numbers."""
    from jaxchair.control.policy import hidden_sizes

    arrays = {k: np.asarray(v) for k, v in network_arrays(gains.network).items()}
    base = {k: float(v) for k, v in as_dict(gains).items() if k != "network"}
    return {
        **base,
        "network": {
            "hidden": list(hidden_sizes(gains.network)),
            "parameters": int(sum(a.size for a in arrays.values())),
            "sha256": params_checksum(arrays),
        },
    }
