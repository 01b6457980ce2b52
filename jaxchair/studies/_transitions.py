"""Where a boolean verdict changes along many lines: a coarse scan, then bisection.

The search math of `jaxchair.studies.boundary` (which runs it on the sweep engine and
labels its dataset), apart so it reads and tests on its own: `locate_transitions` takes
any batched indicator, `sweep_transitions` reads a grid sweep's own transitions.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

INDICATOR = "balanced"
"""The verdict a boundary separates by default."""
VERDICTS = ("balanced", "tracking")
"""The verdicts a boundary can separate (SPEC: `tracking` is balanced and at speed)."""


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
