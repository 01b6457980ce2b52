"""Stability boundaries without dense grids: a coarse scan along lines, then bisection.

`find_boundary(spec, search, tol)` takes a grid `SweepSpec` and one of its axes to search
along. Every combination of the other axes' values is a *line*. The spec's own grid is the
coarse scan (one `run_sweep`); wherever `balanced` changes between two neighbouring coarse
points of a line, that bracket is bisected until it is at most `tol` wide. Each bisection
step evaluates the midpoints of every bracket of every line and controller in one batched,
compiled call (the sweep engine's, compiled once per batch shape), so all lines converge
together in `ceil(log2(spacing / tol))` steps.

A dense grid of spacing `tol` along the search axis locates a crossing to the same ±tol/2;
the dataset states the simulations of both (`n_simulations`, `grid_equivalent_simulations`).

Resolution caveat: bisection refines only the transitions the coarse scan saw. A balanced
(or unbalanced) stretch narrower than the coarse spacing can fall between two coarse points
and be missed entirely, and a bracket holding three crossings yields one of them. Nothing
can rule that out short of a finer scan; `may_have_missed` marks the lines where it is
likelier (see `locate_transitions`).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from jaxchair.io import TRANSITION_DIM, Inventory, add_transitions, append_history
from jaxchair.studies import _durable
from jaxchair.studies._transitions import (
    INDICATOR,
    VERDICTS,
    Transitions,
    _check_tol,
    _verdict_of,
    bisection_steps,
    check_verdict,
    locate_transitions,
    sweep_transitions,
)
from jaxchair.studies.engine import MAX_CHUNK, Engine
from jaxchair.studies.spec import LONG_NAMES, UNITS, GridAxis, SweepSpec
from jaxchair.studies.sweep import run_sweep

BOUNDARY_FILE = "boundary.nc"
MAP_FILE = "boundary_map.png"
__all__ = [
    "BOUNDARY_FILE",
    "INDICATOR",
    "MAP_FILE",
    "MIN_RELATIVE_TOL",
    "TRANSITION_DIM",
    "VERDICTS",
    "Transitions",
    "bisection_steps",
    "boundary_folder",
    "boundary_inventory",
    "check_boundary",
    "check_boundary_folder",
    "check_verdict",
    "compare_to_sweep",
    "find_boundary",
    "grid_equivalent_points",
    "locate_transitions",
    "sweep_transitions",
]


class _Comparison(NamedTuple):
    """A boundary and a grid sweep side by side, line by line (`compare_to_sweep`)."""

    search: str
    line_names: list[str]
    values: np.ndarray  # the sweep's search values
    grid: Transitions  # the sweep's own transitions
    lower: np.ndarray  # the boundary's final brackets, (n_lines, k)
    upper: np.ndarray
    same: np.ndarray  # lines where both count as many transitions
    diff: np.ndarray  # |boundary − sweep's| of matched transitions (NaN on other lines)
    checked: np.ndarray  # sweep points outside every final bracket
    implied: np.ndarray  # `balanced` the boundary implies at each sweep point
    observed: np.ndarray  # `balanced` the sweep saw there


def compare_to_sweep(ds: Any, sweep: Any, controller: str) -> dict[str, Any]:
    """How a boundary agrees with a grid sweep over the same lines (e.g. a dense one).

    Arguments:
    - `ds`: a boundary dataset (`find_boundary`).
    - `sweep`: a grid sweep dataset whose grid has the same line axes and values, and the
      search axis within the boundary's search range.
    - `controller`: which controller.

    Returns plain data: `lines`; `lines_count_differs` (lines where the sweep sees a
    different number of transitions); `max_abs_difference` between matched transitions
    (lines with equal counts; the k-th against the k-th); `resolution`, what both methods
    promise together (`tol / 2` + half the sweep's spacing), and
    `differences_over_resolution`, the matched transitions further apart than that;
    `sweep_points_checked`, the sweep's points outside every final bracket, and
    `sweep_points_disagreeing`, those where `balanced` differs from what the boundary
    implies (its value at the search range's start, flipped at each transition);
    `examples`: up to 10 of each kind of disagreement, with their coordinates. Where the
    counts agree, either kind means `balanced` changes on a finer scale than the two
    resolve (a sliver between the sweep's points or inside a bracket): each result is then
    within its tolerance of *a* crossing, not of the same one.
    """
    c = _compare(ds, sweep, controller)
    resolution = 0.5 * float(ds.attrs["tol"]) + 0.5 * c.grid.spacing
    wide, wrong = _disagreements(c, sweep, resolution)
    return {
        "lines": int(c.grid.count.size),
        "lines_count_differs": int(np.count_nonzero(~c.same)),
        "max_abs_difference": float(np.nanmax(c.diff)) if np.isfinite(c.diff).any() else None,
        "resolution": resolution,
        "differences_over_resolution": len(wide),
        "sweep_points_checked": int(np.count_nonzero(c.checked)),
        "sweep_points_disagreeing": len(wrong),
        "examples": {"over_resolution": wide[:10], "disagreeing": wrong[:10]},
    }


def _compare(ds: Any, sweep: Any, controller: str) -> _Comparison:
    """Check that the sweep covers the boundary's lines, then set each line's transitions
    and `balanced` at each sweep point beside the sweep's."""
    search, verdict = ds.attrs["search_axis"], _verdict_of(ds)
    grid = sweep_transitions(sweep, search, controller, verdict)
    sub = ds.sel(controller=controller)
    inside = sweep[verdict].sel(controller=controller)
    line_names = [d for d in inside.dims if d != search]
    if sorted(line_names) != sorted(d for d in sub["boundary"].dims if d != TRANSITION_DIM):
        raise ValueError(f"boundary: the sweep's line axes {line_names} differ from the boundary's")
    for name in line_names:
        if not np.allclose(sweep[name].values, ds[name].values):
            raise ValueError(f"boundary: the sweep's {name!r} values differ from the boundary's")
    values = np.asarray(sweep[search].values, dtype=float)
    first = float(ds[search].values[0])
    if values.min() < first or values.max() > float(ds[search].values[-1]):
        raise ValueError(f"boundary: the sweep's {search!r} leaves the boundary's search range")
    n_lines = grid.count.size

    def lines_by_k(name: str) -> np.ndarray:
        return sub[name].transpose(*line_names, TRANSITION_DIM).values.reshape(n_lines, -1)

    lower, upper = lines_by_k("boundary_lower"), lines_by_k("boundary_upper")
    count = sub["n_transitions"].transpose(*line_names).values.reshape(n_lines)
    same = count == grid.count
    k = min(lower.shape[1], grid.lower.shape[1])
    diff = np.where(
        same[:, None], np.abs(0.5 * (lower + upper)[:, :k] - grid.boundary[:, :k]), np.nan
    )
    start = sub[verdict].sel({search: first}).transpose(*line_names).values.reshape(n_lines)
    flips = (lower[:, :, None] < values[None, None, :]).sum(axis=1)  # NaN compares False
    implied = start[:, None] ^ (flips % 2 == 1)
    in_bracket = np.any((lower[:, :, None] <= values) & (values <= upper[:, :, None]), axis=1)
    observed = inside.transpose(*line_names, search).values.reshape(n_lines, values.size)
    return _Comparison(
        search, line_names, values, grid, lower, upper, same, diff, ~in_bracket, implied, observed
    )


def _disagreements(
    c: _Comparison, sweep: Any, resolution: float
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Matched transitions further apart than `resolution`, and the checked sweep points
    where `balanced` is not what the boundary implies, each with its coordinates."""
    line_values = [np.asarray(sweep[name].values, dtype=float) for name in c.line_names]

    def where(i: int) -> dict[str, float]:
        index = np.unravel_index(i, tuple(v.size for v in line_values))
        return {n: float(v[j]) for n, v, j in zip(c.line_names, line_values, index, strict=True)}

    wide = [
        {
            **where(i),
            "boundary": float(0.5 * (c.lower[i, t] + c.upper[i, t])),
            "sweep_boundary": float(c.grid.boundary[i, t]),
        }
        for i, t in zip(*np.nonzero(c.diff > resolution), strict=True)
    ]
    wrong = [
        {**where(i), c.search: float(c.values[j]), "inside": bool(c.observed[i, j])}
        for i, j in zip(*np.nonzero(c.checked & (c.implied != c.observed)), strict=True)
    ]
    return wide, wrong


MIN_RELATIVE_TOL = 1e-9
"""The finest `tol` is this fraction of the search range: past it the brackets approach
the axis values' float resolution, and the grid it stands for outgrows any integer."""


def check_boundary(spec: SweepSpec, search: str, tol: Any) -> tuple[GridAxis, float]:
    """Refuse, before any compute, a boundary search `find_boundary` cannot do; returns the
    search axis and `tol` as a float."""
    axis = _search_axis(spec, search)
    tol = _check_tol(tol)
    if spec.precision == "auto":
        raise ValueError(
            "boundary: precision auto is for sweeps (it confirms a map's verdicts); "
            "bisect in float64 or float32"
        )
    span = axis.stop - axis.start
    if tol < MIN_RELATIVE_TOL * span:
        raise ValueError(
            f"boundary: tol {tol:g} is finer than {MIN_RELATIVE_TOL:g} of the search range "
            f"{span:g}; use tol >= {MIN_RELATIVE_TOL * span:g}"
        )
    return axis, tol


def _search_axis(spec: SweepSpec, search: str) -> GridAxis:
    if not isinstance(spec, SweepSpec):
        raise ValueError(f"boundary: spec must be a SweepSpec, got {type(spec).__name__}")
    if not spec.grid:
        raise ValueError("boundary: needs a grid spec (its grid is the coarse scan), not random")
    names = [a.name for a in spec.grid]
    if search not in names:
        raise ValueError(
            f"boundary: search axis {search!r} is not a grid axis of the spec; grid axes: "
            + ", ".join(names)
        )
    axis = next(a for a in spec.grid if a.name == search)
    if axis.count < 2 or not axis.stop > axis.start:
        raise ValueError(
            f"boundary: search axis {search!r} needs start < stop and count >= 2 "
            f"(got {axis.start}:{axis.stop}:{axis.count})"
        )
    return axis


def grid_equivalent_points(axis: GridAxis, tol: float) -> int:
    """Points of a grid of spacing `tol` over the search range (same ±tol/2 resolution)."""
    return int(math.floor((axis.stop - axis.start) / tol + 1e-9)) + 1


class _Lines(NamedTuple):
    """What every step of a boundary search shares: the lines, their inputs, the engines
    (one per batch size) and the bisection's compute seconds so far."""

    spec: SweepSpec
    search: str
    names: list[str]
    shape: tuple[int, ...]
    n_lines: int
    columns: dict[str, np.ndarray]
    devices: list[Any]
    engines: dict[int, Engine]
    seconds: list[float]

    @classmethod
    def of(cls, spec: SweepSpec, search: str, devices: list[Any] | None) -> _Lines:
        """Every combination of the values of the grid axes other than `search`."""
        line_axes = [a for a in spec.grid if a.name != search]
        shape = tuple(a.count for a in line_axes)
        mesh = np.meshgrid(*[a.values() for a in line_axes], indexing="ij")
        columns = {a.name: m.ravel() for a, m in zip(line_axes, mesh, strict=True)}
        devices = list(devices) if devices is not None else jax.local_devices()
        n_lines = int(np.prod(shape, dtype=int))
        names = [a.name for a in line_axes]
        return cls(spec, search, names, shape, n_lines, columns, devices, {}, [0.0])

    def engine_for(self, n: int) -> Engine:
        """The engine for batches of `n` points (a multiple of the devices, at most a chunk)."""
        size = -(-min(n, MAX_CHUNK) // len(self.devices)) * len(self.devices)
        if size not in self.engines:
            self.engines[size] = Engine(self.spec, size, self.devices)
        return self.engines[size]


def find_boundary(
    spec: SweepSpec,
    search: str,
    tol: float,
    *,
    verdict: str = INDICATOR,
    progress: bool = False,
    devices: list[Any] | None = None,
) -> Any:
    """The boundary of the region where a verdict holds along one axis, by bisection.

    Arguments:
    - `spec`: a grid `SweepSpec`; its grid is the coarse scan, and every other setting
      (controllers, fixed inputs, gains, `T`, `dt`, precision, `motor_reaction`, ...)
      applies to every simulation. E.g. grid `theta_b0 = [-0.6, 0.6, 121]`,
      `delta_m_b = [-30, 40, 36]`: 121 lines, scanned every 2 kg.
    - `search`: the grid axis to search along (e.g. `"delta_m_b"`); the other grid axes
      give the lines (every combination of their values).
    - `tol`: largest final bracket width, in the search axis's units (> 0).
    - `verdict`: what the boundary separates: `"balanced"` (default, the paper's question)
      or `"tracking"` (balanced and at the commanded speed, SPEC).
    - `progress`: progress bars on stderr.
    - `devices`: JAX devices to shard each batch over; default the local devices.

    Returns the coarse sweep's `xarray.Dataset` (every SPEC metric over the spec's grid,
    as `run_sweep(spec)` gives it, so `plot_stability_map` draws it) with, over
    `(controller, *line axes, transition)`: `boundary` (bracket midpoint, within `tol / 2`
    of a crossing of the verdict, NaN-padded), `boundary_lower`, `boundary_upper` (the
    final bracket, both simulated) and `{verdict}_below` (the verdict at `boundary_lower`,
    e.g. `balanced_below`);
    over `(controller, *line axes)`: `n_transitions` and `may_have_missed`. Attributes:
    `search_axis`, `verdict`, `tol`, `bisection_iterations`, `n_simulations` (coarse + bisection, all
    controllers), `n_simulations_coarse`, `n_simulations_bisection`,
    `grid_equivalent_simulations` (a grid of spacing `tol` along the same lines) and
    timings. Transitions narrower than the coarse spacing can be missed (module docstring).
    """
    axis, tol = check_boundary(spec, search, tol)
    verdict = check_verdict(verdict)
    started = time.perf_counter()
    coarse = run_sweep(spec, progress=progress, devices=devices)
    lines = _Lines.of(spec, search, devices)
    results = {c: _bisect(lines, axis, tol, coarse, c, progress, verdict) for c in spec.controllers}
    compile_seconds = (s for e in lines.engines.values() for s in e.compile_seconds.values())
    timings = {
        "bisection_compute_seconds": lines.seconds[0],
        "bisection_compile_seconds": float(sum(compile_seconds)),
        "wall_seconds": time.perf_counter() - started,
    }
    return _to_dataset(lines, axis, tol, coarse, results, timings, verdict)


def _bisect(
    lines: _Lines,
    axis: GridAxis,
    tol: float,
    coarse: Any,
    controller: str,
    progress: bool,
    verdict: str,
) -> Transitions:
    """One controller's transitions: the coarse sweep's brackets, bisected in batches."""
    from tqdm import tqdm  # only searches that bisect pay for it

    inside = (
        coarse[verdict]
        .sel(controller=controller)
        .transpose(*lines.names, lines.search)
        .values.reshape(lines.n_lines, axis.count)
    )
    n_brackets = int(np.count_nonzero(inside[:, 1:] != inside[:, :-1]))
    engine = lines.engine_for(max(n_brackets, 1))
    steps = bisection_steps(float(np.max(np.diff(axis.values()))), tol) if n_brackets else 0
    if steps:
        engine.prepare(controller)  # compiled once; timed apart from the bisection
    bar = tqdm(total=steps, desc=f"bisect {controller}", unit="step", disable=not progress)

    def evaluate(line: np.ndarray, s: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        points = {name: col[line] for name, col in lines.columns.items()}
        points[lines.search] = s
        out = []
        for lo in range(0, s.size, engine.chunk_size):
            chunk = {k: v[lo : lo + engine.chunk_size] for k, v in points.items()}
            out.append(engine.run(controller, chunk)[verdict])
        lines.seconds[0] += time.perf_counter() - t0
        bar.update(1)
        return np.concatenate(out)

    try:
        return locate_transitions(
            evaluate, axis.values(), tol, lines.n_lines, inside=inside, line_shape=lines.shape
        )
    finally:
        bar.close()


def _to_dataset(
    lines: _Lines,
    axis: GridAxis,
    tol: float,
    coarse: Any,
    results: dict[str, Transitions],
    timings: dict[str, float],
    verdict: str,
) -> Any:
    """The coarse sweep's dataset with the transitions and the search's attributes added
    (`jaxchair.io.add_transitions`)."""
    fields = ("lower", "upper", "below", "count", "may_have_missed")
    return add_transitions(
        coarse,
        {c: {f: getattr(results[c], f) for f in fields} for c in lines.spec.controllers},
        line_names=lines.names,
        line_shape=lines.shape,
        verdict=verdict,
        units=UNITS.get(axis.name, "1"),
        long_name=LONG_NAMES.get(axis.name, axis.name),
        attrs={
            **_search_attrs(lines, axis, tol, coarse, results),
            "verdict": verdict,
            "compute_seconds": float(coarse.attrs["compute_seconds"])
            + timings["bisection_compute_seconds"],
            "compile_seconds": float(coarse.attrs["compile_seconds"])
            + timings["bisection_compile_seconds"],
            **timings,
        },
        # the coarse grid's only
        drop_attrs=("wall_seconds_last_session", "lane_steps_last_session"),
    )


def _search_attrs(
    lines: _Lines, axis: GridAxis, tol: float, coarse: Any, results: dict[str, Transitions]
) -> dict[str, Any]:
    """The search's global attributes: its axes, tolerance, simulation counts (against a
    grid of spacing `tol`) and the coarse sweep's seconds."""
    n_controllers = len(lines.spec.controllers)
    n_coarse = int(lines.spec.n_points) * n_controllers
    n_bisect = sum(r.bisection_evaluations for r in results.values())
    return {
        "title": "jaxchair boundary",
        "history": append_history(
            coarse.attrs, time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "find_boundary"
        ),
        "search_axis": axis.name,
        "line_axes": ", ".join(lines.names),
        "tol": tol,
        "coarse_spacing": float(np.max(np.diff(axis.values()))),
        "bisection_iterations": max(r.iterations for r in results.values()),
        "n_simulations": n_coarse + n_bisect,
        "n_simulations_coarse": n_coarse,
        "n_simulations_bisection": n_bisect,
        "grid_equivalent_simulations": lines.n_lines
        * grid_equivalent_points(axis, tol)
        * n_controllers,
        "coarse_compute_seconds": float(coarse.attrs["compute_seconds"]),
        "coarse_compile_seconds": float(coarse.attrs["compile_seconds"]),
    }


# -- the folder -------------------------------------------------------------------------


def boundary_inventory() -> Inventory:
    """A `jaxchair boundary` folder: `boundary.nc` and `boundary_map.png`."""
    return Inventory("boundary", frozenset({BOUNDARY_FILE, MAP_FILE}))


def check_boundary_folder(out: str | Path) -> bool:
    """Refuse, before any compute, a folder `boundary_folder` would refuse (in use, or
    holding what a boundary does not write); whether it holds a boundary already. Its two
    files are recomputed whole, so a boundary there is replaced, not resumed."""
    out = Path(out)
    _durable.check_guarded(out, boundary_inventory())
    return (out / BOUNDARY_FILE).exists()


@contextlib.contextmanager
def boundary_folder(out: str | Path) -> Iterator[Path]:
    """Hold `out`'s lock while a boundary is computed and written into it (a killed run's
    temporary files are removed first; its results stay until replaced)."""
    with _durable.guarded(Path(out), boundary_inventory(), "jaxchair boundary", results=False):
        yield Path(out)
