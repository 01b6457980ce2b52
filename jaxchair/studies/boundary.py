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

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import numpy as np

from jaxchair.io._cf import append_history, flag_attrs
from jaxchair.studies.engine import MAX_CHUNK, Engine
from jaxchair.studies.spec import LONG_NAMES, UNITS, GridAxis, SweepSpec
from jaxchair.studies.sweep import run_sweep

INDICATOR = "balanced"
"""The verdict a boundary separates by default."""
VERDICTS = ("balanced", "tracking")
"""The verdicts a boundary can separate (SPEC: `tracking` is balanced and at speed)."""
TRANSITION_DIM = "transition"


def check_verdict(verdict: Any) -> str:
    """`verdict` if a boundary can separate it, else a `ValueError` naming the choices."""
    if verdict not in VERDICTS:
        raise ValueError(f"boundary: verdict {verdict!r} is not one of {', '.join(VERDICTS)}")
    return verdict


def _verdict_of(ds: Any) -> str:
    """The verdict a boundary dataset separates (`balanced` for files before the choice)."""
    return ds.attrs.get("verdict", INDICATOR)


@dataclasses.dataclass(frozen=True)
class Transitions:
    """Where a boolean indicator changes along each of `n_lines` lines (NaN/False padded).

    Arguments:
    - `lower`, `upper`: `(n_lines, k)` final bracket ends; the indicator was evaluated at
      both and differs between them (`upper - lower <= tol`). `k` is the largest number of
      transitions on any line (at least 1); unused slots are NaN.
    - `below`: `(n_lines, k)` the indicator's value at `lower` (False in unused slots).
    - `count`: `(n_lines,)` transitions found on each line.
    - `may_have_missed`: `(n_lines,)` lines where the coarse scan is likelier to have missed
      transitions (see `locate_transitions`).
    - `spacing`: the coarse scan's largest spacing.
    - `iterations`: bisection steps taken (every bracket takes the same number).
    - `coarse_evaluations`, `bisection_evaluations`: indicator evaluations of each phase.
    """

    lower: np.ndarray
    upper: np.ndarray
    below: np.ndarray
    count: np.ndarray
    may_have_missed: np.ndarray
    spacing: float
    iterations: int
    coarse_evaluations: int
    bisection_evaluations: int

    @property
    def boundary(self) -> np.ndarray:
        """Midpoint of each final bracket: within `tol / 2` of a crossing."""
        return 0.5 * (self.lower + self.upper)


def bisection_steps(spacing: float, tol: float) -> int:
    """Halvings that take a bracket `spacing` wide to at most `tol` (as floats halve)."""
    steps, width = 0, float(spacing)
    while width > tol:
        width *= 0.5
        steps += 1
    return steps


def _check_tol(tol: Any) -> float:
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol):
        raise ValueError(f"boundary: tol must be a finite number > 0, got {tol!r}")
    if not tol > 0:
        raise ValueError(f"boundary: tol must be > 0, got {tol!r}")
    return float(tol)


def _single_point_runs(inside: np.ndarray) -> np.ndarray:
    """Lines with an interior coarse point whose value differs from both neighbours."""
    if inside.shape[1] < 3:
        return np.zeros(inside.shape[0], dtype=bool)
    mid = inside[:, 1:-1]
    return np.any((mid != inside[:, :-2]) & (mid != inside[:, 2:]), axis=1)


def _count_changes_nearby(count: np.ndarray) -> np.ndarray:
    """Where a line's transition count differs from a neighbouring line's, along any axis."""
    flag = np.zeros(count.shape, dtype=bool)
    for axis in range(count.ndim):
        step = np.diff(count, axis=axis) != 0
        pad_before = [(0, 0)] * count.ndim
        pad_after = [(0, 0)] * count.ndim
        pad_before[axis], pad_after[axis] = (1, 0), (0, 1)
        flag |= np.pad(step, pad_before) | np.pad(step, pad_after)
    return flag


def locate_transitions(
    evaluate: Callable[[np.ndarray, np.ndarray], np.ndarray],
    values: np.ndarray,
    tol: float,
    n_lines: int,
    inside: np.ndarray | None = None,
    line_shape: tuple[int, ...] | None = None,
) -> Transitions:
    """Every change of a boolean indicator along many lines: coarse scan, then bisection.

    Arguments:
    - `evaluate`: `(line, s) -> indicator`, batched: `line` an integer array of line
      indices, `s` the same length of search values; returns booleans. Each bisection step
      is one call with every bracket's midpoint.
    - `values`: the coarse scan's search values, increasing (at least 2).
    - `tol`: largest final bracket width (> 0); the midpoint is then within `tol / 2`.
    - `n_lines`: the number of lines.
    - `inside`: `(n_lines, len(values))` the indicator on the coarse scan, if already known
      (e.g. from a sweep); otherwise it is evaluated here in one call.
    - `line_shape`: the lines as a C-order grid (default a 1-D row), for `may_have_missed`.

    Every coarse sign change becomes a bracket, bisected to `tol`. A line is marked
    `may_have_missed` where the scan saw a feature at its resolution limit (an interior
    coarse point unlike both its neighbours) or where its number of transitions differs
    from a neighbouring line's: features narrower than the coarse spacing can be missed
    anywhere, and these are the places where one is known to be near.
    """
    tol = _check_tol(tol)
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.size < 2 or not np.all(np.diff(values) > 0):
        raise ValueError("boundary: the coarse search values must be >= 2 increasing numbers")
    m = values.size
    coarse_evaluations = 0
    if inside is None:
        line = np.repeat(np.arange(n_lines), m)
        inside = np.asarray(evaluate(line, np.tile(values, n_lines)), dtype=bool)
        coarse_evaluations = line.size
    inside = np.asarray(inside, dtype=bool).reshape(n_lines, m)
    line_shape = (n_lines,) if line_shape is None else tuple(line_shape)

    line, j = np.nonzero(inside[:, 1:] != inside[:, :-1])  # row-major: in order along a line
    lower, upper = values[j], values[j + 1]
    below = inside[line, j]
    spacing = float(np.max(np.diff(values)))
    iterations = bisection_steps(spacing, tol) if line.size else 0
    for _ in range(iterations):
        mid = 0.5 * (lower + upper)
        same = np.asarray(evaluate(line, mid), dtype=bool) == below
        lower = np.where(same, mid, lower)
        upper = np.where(same, upper, mid)

    count = np.bincount(line, minlength=n_lines)
    k = max(1, int(count.max(initial=0)))
    slot = np.arange(line.size) - np.repeat(np.cumsum(count) - count, count)
    out_lower = np.full((n_lines, k), np.nan)
    out_upper = np.full((n_lines, k), np.nan)
    out_below = np.zeros((n_lines, k), dtype=bool)
    out_lower[line, slot], out_upper[line, slot], out_below[line, slot] = lower, upper, below
    missed = _single_point_runs(inside) | _count_changes_nearby(count.reshape(line_shape)).ravel()
    return Transitions(
        lower=out_lower,
        upper=out_upper,
        below=out_below,
        count=count,
        may_have_missed=missed,
        spacing=spacing,
        iterations=iterations,
        coarse_evaluations=coarse_evaluations,
        bisection_evaluations=int(line.size) * iterations,
    )


def sweep_transitions(
    ds: Any, search: str, controller: str, verdict: str = INDICATOR
) -> Transitions:
    """The transitions of a verdict a grid sweep shows along `search`, without bisection:
    each bracket is two neighbouring grid points (`boundary` their midpoint).

    Arguments:
    - `ds`: a grid sweep dataset (`run_sweep`, or `find_boundary`'s coarse part).
    - `search`: the grid axis the lines run along; the other grid axes give the lines.
    - `controller`: which controller's outcomes.
    - `verdict`: `"balanced"` (default) or `"tracking"`.
    """
    inside = ds[check_verdict(verdict)].sel(controller=controller)
    if search not in inside.dims:
        raise ValueError(
            f"boundary: {search!r} is not a grid axis of the dataset; axes: "
            + ", ".join(d for d in inside.dims)
        )
    line_names = [d for d in inside.dims if d != search]
    line_shape = tuple(inside.sizes[d] for d in line_names)
    values = np.asarray(ds[search].values, dtype=float)
    n_lines = int(np.prod(line_shape, dtype=int))
    array = inside.transpose(*line_names, search).values.reshape(n_lines, values.size)

    def never(line: np.ndarray, s: np.ndarray) -> np.ndarray:
        raise AssertionError("a grid's transitions need no further evaluation")

    spacing = float(np.max(np.diff(values)))
    return locate_transitions(never, values, spacing, n_lines, inside=array, line_shape=line_shape)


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
    from tqdm import tqdm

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
    """The coarse sweep's dataset with the transitions and the search's attributes added."""
    k = max(r.lower.shape[1] for r in results.values())
    ds = coarse.assign(**_transition_variables(lines, results, k, verdict))
    ds = ds.assign_coords(
        {
            TRANSITION_DIM: (
                TRANSITION_DIM,
                np.arange(k),
                {"units": "1", "long_name": "index of the transition along the line"},
            )
        }
    )
    _describe_transitions(ds, axis, verdict)
    ds.attrs.update(_search_attrs(lines, axis, tol, coarse, results))
    ds.attrs["verdict"] = verdict
    ds.attrs.update(
        {
            "compute_seconds": float(coarse.attrs["compute_seconds"])
            + timings["bisection_compute_seconds"],
            "compile_seconds": float(coarse.attrs["compile_seconds"])
            + timings["bisection_compile_seconds"],
            **timings,
        }
    )
    ds.attrs.pop("wall_seconds_last_session", None)
    ds.attrs.pop("lane_steps_last_session", None)  # the coarse grid's only
    return ds


def _transition_variables(
    lines: _Lines, results: dict[str, Transitions], k: int, verdict: str
) -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
    """The new variables: each controller's transitions padded to `k` slots, on the line
    axes (`boundary*`, `{verdict}_below`), and the per-line counts and flags."""
    controllers, line_names, line_shape = list(lines.spec.controllers), lines.names, lines.shape

    def stack(field: str, fill: Any) -> np.ndarray:
        arrays = []
        for c in controllers:
            a = getattr(results[c], field)
            a = np.pad(a, ((0, 0), (0, k - a.shape[1])), constant_values=fill)
            arrays.append(a.reshape(*line_shape, k))
        return np.stack(arrays)

    def per_line(field: str) -> np.ndarray:
        return np.stack([getattr(results[c], field).reshape(line_shape) for c in controllers])

    dims = ("controller", *line_names, TRANSITION_DIM)
    line_dims = ("controller", *line_names)
    lower, upper = stack("lower", np.nan), stack("upper", np.nan)
    return {
        "boundary": (dims, 0.5 * (lower + upper)),
        "boundary_lower": (dims, lower),
        "boundary_upper": (dims, upper),
        f"{verdict}_below": (dims, stack("below", False)),
        "n_transitions": (line_dims, per_line("count").astype(np.int64)),
        "may_have_missed": (line_dims, per_line("may_have_missed")),
    }


def _describe_transitions(ds: Any, axis: GridAxis, verdict: str) -> None:
    """The new variables' CF attributes: units and long names, or a flag's meanings."""
    units = UNITS.get(axis.name, "1")
    name = LONG_NAMES.get(axis.name, axis.name)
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
