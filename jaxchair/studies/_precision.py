"""`precision = "auto"`: a sweep in float32, then float64 for the scenarios whose float32
verdict cannot be trusted.

Why the rule is what it is. Rounding makes a float32 trajectory part from the float64 one:
a difference of one rounding (1e-7) grows as e^(λt), λ the rate at which nearby
trajectories separate. What a run shows is each verdict's *margin*
(`jaxchair.sim._metrics.verdict_margins`): its distance to its threshold as a fraction of
it, whose sign is the verdict. A float32 verdict is wrong only where float64's margin has
the other sign. Three things can make it so:

- **A fall ends the run**, at the step that crossed the fall angle (a divergence at the
  first non-finite state). Its largest pitch is that step's, past the angle by whatever
  the step overshot (20 % in issue 23's sample 1935), not how close float64 came (97.8 %
  there, and no fall): a fall's own numbers cannot vouch for it. Likewise an overrun that
  `stop_at = "overrun"` ends.
- **A run that did not settle** (not `balanced`: it fell, its pendulum left its range, or
  it is still moving at the end) is not held near an equilibrium that pulls trajectories
  together, and λ can be positive: with torque limits, motor lag and noise, QSMC chairs
  whose pendulum spins round part so far that float32 stays up (pitch peaking at 0.35 θ_fall)
  where float64 falls, or the reverse. No margin of such a run bounds float64's.
- **A settled run near a threshold**: once settled, the difference stays about as small
  as it was, so its margins are float64's to within a small spread, and a verdict is trusted
  where every margin (fall, balanced, tracking, pendulum range, torque limit) is at least
  `MARGIN` from zero. A compound verdict's margin is the least of its parts', so one test
  per margin covers `balanced` and `tracking`.

So float32 is trusted only for settled runs far from every threshold; every other run, and
every invalid input (whether a borderline input is a chair can depend on its rounding), is
re-run in float64. On a grid, a scenario with a neighbour (one step along any axis) of
another verdict is re-run too (the boundary passes between them), and that check is
repeated on the new verdicts.

The re-runs' float64 numbers replace the float32 ones.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jaxchair.studies.spec import SweepSpec

MARGIN = 0.1
"""How close to zero a settled float32 run's verdict margin may be and still be trusted:
0.1 (10 % of the threshold). Near a threshold (|margin| < 0.5), the margins of settled runs
differed from float64's by at most 0.0025 on random designs at T = 20 s (four controllers,
with and without torque limits, lag, noise and delay; docs/sweeps.md, "Mixed precision"),
so 0.1 leaves a factor of 40."""

MARGINS = ("margin_fall", "margin_balanced", "margin_tracking", "margin_pendulum", "margin_torque")
"""The verdict margins that decide trust: one per verdict in the dataset."""

GRID_VERDICTS = ("fell", "balanced", "tracking", "pendulum_overrun")
"""The verdicts a grid neighbour is compared in (a divergence is a fall)."""


def untrusted(spec: SweepSpec, metrics: dict[str, np.ndarray]) -> np.ndarray:
    """Which scenarios' float32 `metrics` (flat, one controller) need a float64 run.

    Arguments:
    - `spec`: the sweep (its grid, if any).
    - `metrics`: metric name -> float32 values, one per scenario (`Metrics`' fields).
    """
    # Not settled (fell, diverged, overran, still moving, or an invalid input: balanced is
    # false for each): its trajectory may have parted from float64's by any amount.
    flags = ~metrics["balanced"]
    for name in MARGINS:
        flags |= np.abs(metrics[name]) <= MARGIN  # NaN (invalid input) is flagged above
    if spec.grid:
        flags |= _neighbours_disagree(spec, metrics)
    return flags


def _neighbours_disagree(spec: SweepSpec, metrics: dict[str, np.ndarray]) -> np.ndarray:
    """Grid scenarios with a neighbour (one step along any axis) of another verdict."""
    shape = tuple(a.count for a in spec.grid)
    verdict = sum(metrics[v].astype(np.int8) << i for i, v in enumerate(GRID_VERDICTS))
    verdict = verdict.reshape(shape)
    out = np.zeros(shape, bool)
    for axis in range(len(shape)):
        differ = np.diff(verdict, axis=axis) != 0
        lo = [slice(None)] * len(shape)
        hi = [slice(None)] * len(shape)
        lo[axis], hi[axis] = slice(None, -1), slice(1, None)
        out[tuple(lo)] |= differ
        out[tuple(hi)] |= differ
    return out.ravel()


def confirm(
    spec: SweepSpec,
    points: dict[str, np.ndarray],
    metrics: dict[str, dict[str, np.ndarray]],
    run: Any,
) -> dict[str, np.ndarray]:
    """Re-run in float64 the untrusted scenarios of each controller's float32 `metrics`
    (replaced in place, every metric then float64), then those whose grid neighbour's
    verdict the re-run changed, until none is left; which were re-run, by controller.

    Arguments:
    - `spec`: the sweep.
    - `points`: input name -> every scenario's value (flat).
    - `metrics`: controller -> metric name -> float32 values (flat); updated in place.
    - `run`: `run(controller, points, index)` computes float64 metrics of the given
      scenarios, `index` their flat indices (their noise keys).
    """
    confirmed = {}
    n_steps = spec.config.n_steps
    for controller, values in metrics.items():
        # Longest first (float32's fall time, else the horizon): the re-run's last lanes
        # then hold short runs, not a few full horizons with every other lane idle.
        steps = np.where(values["fell"], np.nan_to_num(values["t_fall"]) / spec.config.dt, n_steps)
        for name, v in values.items():
            if v.dtype.kind == "f":
                values[name] = v.astype(np.float64)
        done = np.zeros(len(steps), bool)
        flags = untrusted(spec, values)
        while (flags & ~done).any():
            index = np.flatnonzero(flags & ~done)
            index = index[np.argsort(-steps[index], kind="stable")]
            again = run(controller, {k: v[index] for k, v in points.items()}, index)
            for name, v in again.items():
                values[name][index] = v
            done[index] = True
            # A verdict float64 changed may now differ from a trusted neighbour's.
            flags = _neighbours_disagree(spec, values) if spec.grid else done
        confirmed[controller] = done
    return confirmed
