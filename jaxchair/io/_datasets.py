"""Study datasets, built, written and read in one place: sweeps, boundaries, sensitivity runs.

Every study labels its results here (`sweep_dataset`, `add_transitions`, `label_design`,
`indices_dataset`) and writes them with one CF writer (`save_dataset`, CF-1.10 NetCDF-4
through `jaxchair.io._cf`); `read_dataset` reads a file back exactly as it was written. The
studies hand over plain arrays and names: nothing here knows a spec.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxchair._version import __version__
from jaxchair.io._atomic import atomic_path
from jaxchair.io._cf import decode as cf_decode
from jaxchair.io._cf import encode as cf_encode
from jaxchair.io._cf import flag_attrs, global_attrs
from jaxchair.io._space import named_write_errors
from jaxchair.sim import (
    METRIC_FLAG_MEANINGS,
    METRIC_LONG_NAMES,
    METRIC_NAMES,
    METRIC_NAN_MISSING,
    METRIC_UNITS,
)

CONFIRMED = "confirmed_float64"
"""The variable of a `precision = "auto"` dataset: which scenarios were re-run in float64."""
TRANSITION_DIM = "transition"
NAN_MISSING = METRIC_NAN_MISSING | {"boundary", "boundary_lower", "boundary_upper"}
"""Variables of sweep and boundary datasets in which NaN means "missing" (`_FillValue`):
metrics that can be "none", and the NaN padding of a boundary's transitions."""


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def metric_attrs(name: str) -> dict[str, Any]:
    """A metric's CF attributes: `units` and `long_name`, or a boolean's flag attributes."""
    if name in METRIC_FLAG_MEANINGS:
        return flag_attrs(METRIC_LONG_NAMES[name], METRIC_FLAG_MEANINGS[name])
    return {"units": METRIC_UNITS[name], "long_name": METRIC_LONG_NAMES[name]}


def sweep_dataset(
    metrics: Mapping[str, Mapping[str, np.ndarray]],
    controllers: Sequence[str],
    *,
    grid: Sequence[tuple[str, np.ndarray]] | None,
    points: Mapping[str, np.ndarray],
    axis_attrs: Mapping[str, dict[str, str]],
    attrs: Mapping[str, Any],
    confirmed: Mapping[str, np.ndarray] | None = None,
) -> Any:
    """Label the flat per-controller metrics of a sweep as an `xarray.Dataset`.

    Arguments:
    - `metrics`: controller -> metric name -> values over every scenario (C order).
    - `controllers`: the `controller` dimension, in order.
    - `grid`: `(axis name, values)` of each grid axis, one dimension each; None for a
      random or explicit design, which gets a `sample` dimension with `points` (input ->
      values) as its coordinates.
    - `axis_attrs`: each input's `units` and `long_name`.
    - `attrs`: the study's global attributes (spec, design, models, timings, ...), after
      the CF ones, the versions and `created`.
    - `confirmed`: precision "auto": which scenarios were re-run in float64, by controller.
    """
    import xarray as xr  # heavy, and needed only once results exist

    if grid:
        dims = ("controller", *[name for name, _ in grid])
        shape = tuple(len(values) for _, values in grid)
        coords: dict[str, Any] = {
            name: (name, values, dict(axis_attrs[name])) for name, values in grid
        }
    else:
        n_points = len(next(iter(next(iter(metrics.values())).values())))
        dims = ("controller", "sample")
        shape = (n_points,)
        coords = {
            "sample": (
                "sample",
                np.arange(n_points),
                {"units": "1", "long_name": "index of the random sample"},
            )
        }
        coords.update({k: ("sample", v, dict(axis_attrs[k])) for k, v in points.items()})
    coords["controller"] = ("controller", list(controllers), {"long_name": "controller"})
    data_vars = {
        name: (
            dims,
            np.stack([metrics[c][name].reshape(shape) for c in controllers]),
            metric_attrs(name),
        )
        for name in METRIC_NAMES
    }
    if confirmed is not None:
        data_vars[CONFIRMED] = (
            dims,
            np.stack([confirmed[c].reshape(shape) for c in controllers]),
            flag_attrs(
                "confirmed in float64: the float32 run did not settle (fell, diverged, "
                "overran or still moved at the end), or a verdict was near its threshold "
                "or, on a grid, differed from a neighbour's, and these numbers are float64's",
                "float32 float64",
            ),
        )
    ds = xr.Dataset(data_vars, coords=coords)
    created = _now()
    own = dict(attrs)
    ds.attrs.update(
        {
            **global_attrs("jaxchair sweep", created, "run_sweep"),
            **{k: own.pop(k) for k in ("spec", "design", "models") if k in own},
            "jaxchair_version": __version__,
            "jax_version": jax.__version__,
            "created": created,
            **own,
        }
    )
    return ds


def add_transitions(
    coarse: Any,
    transitions: Mapping[str, Mapping[str, np.ndarray]],
    *,
    line_names: Sequence[str],
    line_shape: tuple[int, ...],
    verdict: str,
    units: str,
    long_name: str,
    attrs: Mapping[str, Any],
    drop_attrs: Sequence[str] = (),
) -> Any:
    """A boundary's dataset: the coarse sweep's with each controller's transitions added.

    Arguments:
    - `coarse`: the coarse scan's sweep dataset.
    - `transitions`: controller -> `lower`, `upper` (`(n_lines, k_c)`, NaN-padded), `below`
      (the verdict at `lower`), `count` and `may_have_missed` (`(n_lines,)`).
    - `line_names`, `line_shape`: the line axes and their sizes (C order).
    - `verdict`: the verdict separated (`{verdict}_below`).
    - `units`, `long_name`: the search axis's.
    - `attrs`: the search's global attributes, set in this order; `drop_attrs` those of
      the coarse sweep that do not hold for the whole search.
    """
    controllers = list(coarse["controller"].values)
    k = max(t["lower"].shape[1] for t in transitions.values())

    def stack(field: str, fill: Any) -> np.ndarray:
        arrays = []
        for c in controllers:
            a = transitions[c][field]
            a = np.pad(a, ((0, 0), (0, k - a.shape[1])), constant_values=fill)
            arrays.append(a.reshape(*line_shape, k))
        return np.stack(arrays)

    def per_line(field: str) -> np.ndarray:
        return np.stack([transitions[c][field].reshape(line_shape) for c in controllers])

    dims = ("controller", *line_names, TRANSITION_DIM)
    line_dims = ("controller", *line_names)
    lower, upper = stack("lower", np.nan), stack("upper", np.nan)
    ds = coarse.assign(
        boundary=(dims, 0.5 * (lower + upper)),
        boundary_lower=(dims, lower),
        boundary_upper=(dims, upper),
        **{f"{verdict}_below": (dims, stack("below", False))},
        n_transitions=(line_dims, per_line("count").astype(np.int64)),
        may_have_missed=(line_dims, per_line("may_have_missed")),
    )
    ds = ds.assign_coords(
        {
            TRANSITION_DIM: (
                TRANSITION_DIM,
                np.arange(k),
                {"units": "1", "long_name": "index of the transition along the line"},
            )
        }
    )
    _describe_transitions(ds, verdict, units, long_name)
    ds.attrs.update(attrs)
    for key in drop_attrs:
        ds.attrs.pop(key, None)
    return ds


def _describe_transitions(ds: Any, verdict: str, units: str, name: str) -> None:
    """A boundary's variables' CF attributes: units and long names, or a flag's meanings."""
    ds["boundary"].attrs.update(
        units=units,
        long_name=f"{name} where `{verdict}` changes (bracket midpoint, within tol/2)",
    )
    ds["boundary_lower"].attrs.update(units=units, long_name="final bracket, lower end")
    ds["boundary_upper"].attrs.update(units=units, long_name="final bracket, upper end")
    ds[f"{verdict}_below"].attrs.update(
        flag_attrs(f"`{verdict}` at boundary_lower", f"not_{verdict} {verdict}")
    )
    ds["n_transitions"].attrs.update(units="1", long_name="transitions found along the line")
    ds["may_have_missed"].attrs.update(
        flag_attrs(
            "coarse scan at its resolution limit here (a single-point feature, or a transition "
            "count unlike a neighbouring line's): transitions narrower than the coarse spacing "
            "may be missed; they can be missed on any line",
            "resolved at_resolution_limit",
        )
    )


def label_design(ds: Any, blocks: int, roles: Sequence[str]) -> Any:
    """A sensitivity analysis's runs (a `sample` dataset) with each run's `block` (base
    sample) and `role` in it (`roles`, the runs of one block in order)."""
    return ds.assign_coords(
        block=("sample", np.repeat(np.arange(blocks), len(roles))),
        role=("sample", np.tile(list(roles), blocks)),
    )


def indices_dataset(
    indices: Mapping[str, Mapping[str, Mapping[str, Mapping[str, float]]]],
    outputs: Sequence[str],
    inputs: Sequence[str],
    keys: Sequence[str],
) -> Any:
    """Sensitivity indices (controller -> output -> input -> key -> value) as an
    `xarray.Dataset`: one variable per key over `controller` x `output` x `input`."""
    import xarray as xr  # heavy, and needed only once results exist

    controllers = list(indices)
    data = {
        key: (
            ("controller", "output", "input"),
            np.array(
                [[[indices[c][o][n][key] for n in inputs] for o in outputs] for c in controllers],
                dtype=float,
            ),
        )
        for key in keys
    }
    coords = {"controller": controllers, "output": list(outputs), "input": list(inputs)}
    return xr.Dataset(data, coords=coords)


def save_dataset(ds: Any, path: str | Path) -> None:
    """Write a study's dataset as CF-1.10 NetCDF-4, atomically (no temporary file stays on
    failure); `read_dataset` reads it back as it was (`jaxchair.io._cf`)."""
    ds, encoding = cf_encode(ds, NAN_MISSING)
    with atomic_path(path) as tmp, named_write_errors(path, ds.nbytes):
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)  # hides ENOSPC and EFBIG


def read_dataset(path: str | Path, what: str = "sweep") -> Any:
    """The dataset `save_dataset` wrote at `path`, loaded; `ValueError` if there is none
    (`what` names the kind in the message)."""
    import xarray as xr  # heavy, and needed only when a file is read

    path = Path(path)
    if not path.exists():
        raise ValueError(f"no {what} dataset at {str(path)!r}")
    with xr.open_dataset(path, engine="netcdf4") as ds:
        return cf_decode(ds.load())
