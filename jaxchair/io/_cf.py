"""CF conventions (CF-1.10) for the NetCDF files jaxchair writes: sweeps, boundaries, runs.

What makes a file self-describing for a reader outside Python (`ncdump -h`, MATLAB,
Julia, a CF checker): global `Conventions`, `title`, `source`, `history`, `references`;
every variable with `units` (UDUNITS spelling) and a `long_name`; booleans as CF flags
(int8 0/1 with `flag_values` and `flag_meanings`; xarray's own `dtype: bool` marker makes
them read back as booleans); no `_FillValue` on coordinates, nor on variables in which NaN
never means "missing".

CF requires coordinate variables (a variable named as its dimension) to be numeric. A
string index such as `controller` is therefore written the CF way, as labels (CF §6.1): a
string auxiliary coordinate `controller_name(controller)`; `decode` (and so
`jaxchair.load_dataset`) turns it back into the `controller` index, so a dataset reads back
exactly as it was written.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

import numpy as np

from jaxchair._version import __version__

CONVENTIONS = "CF-1.10"
REFERENCES = (
    'A JAX simulation of the chairs of "An Approach on Velocity and Stability Control of a '
    'Two-Wheeled Robotic Wheelchair"'
)
LABEL_SUFFIX = "_name"
"""A string index `NAME` is written as the string auxiliary coordinate `NAME_name`."""
FLAG_VALUES = np.array([0, 1], dtype=np.int8)


def flag_attrs(long_name: str, meanings: str) -> dict[str, Any]:
    """The attributes of a boolean variable as a CF flag: `meanings` names 0, then 1."""
    if len(meanings.split()) != 2:
        raise ValueError(f"a boolean flag needs two meanings (0, 1), got {meanings!r}")
    return {"long_name": long_name, "flag_values": FLAG_VALUES.copy(), "flag_meanings": meanings}


def global_attrs(title: str, created: str, what: str) -> dict[str, str]:
    """`Conventions`, `title`, `source`, `history` (one line: `created` and `what` wrote it)
    and `references` of a file jaxchair writes."""
    return {
        "Conventions": CONVENTIONS,
        "title": title,
        "source": f"jaxchair {__version__}",
        "history": f"{created} {what} (jaxchair {__version__})",
        "references": REFERENCES,
    }


def append_history(attrs: Mapping[str, Any], created: str, what: str) -> str:
    """`attrs`'s `history` with one more line (CF: newest last)."""
    line = f"{created} {what} (jaxchair {__version__})"
    old = str(attrs.get("history", "")).rstrip("\n")
    return f"{old}\n{line}" if old else line


def _is_string(values: Any) -> bool:
    return np.asarray(values).dtype.kind in "USO"


def encode(ds: Any, nan_missing: Collection[str] = ()) -> tuple[Any, dict[str, dict]]:
    """The dataset to write and its `to_netcdf` encoding, CF style (nothing computed changes).

    Arguments:
    - `ds`: an xarray Dataset as jaxchair builds it (string indexes allowed).
    - `nan_missing`: variables in which NaN means "missing": they keep xarray's
      `_FillValue = NaN`; every other variable and every coordinate gets none.
    """
    labels = {
        name: f"{name}{LABEL_SUFFIX}"
        for name in ds.indexes
        if ds[name].dims == (name,) and _is_string(ds[name].values)
    }
    for name, label in labels.items():
        if label in ds.variables:
            raise ValueError(f"cannot label index {name!r}: the dataset has a {label!r}")
        ds = ds.assign_coords({label: (name, np.asarray(ds[name].values), ds[name].attrs)})
        ds = ds.drop_vars(name)
    encoding: dict[str, dict] = {}
    for name, var in ds.variables.items():
        if _is_string(var.values):
            continue
        if name in ds.coords or name not in nan_missing:
            encoding[name] = {"_FillValue": None}
    return ds, encoding


def decode(ds: Any) -> Any:
    """Undo `encode`'s labels: each `NAME_name(NAME)` of a dimension without its own
    variable becomes the index `NAME` again (a file without labels passes unchanged)."""
    for dim in list(ds.dims):
        label = f"{dim}{LABEL_SUFFIX}"
        if dim in ds.variables or label not in ds.coords or ds[label].dims != (dim,):
            continue
        attrs = dict(ds[label].attrs)
        values = ds[label].values
        ds = ds.drop_vars(label).assign_coords({dim: values})
        ds[dim].attrs.update(attrs)
    return ds
