"""`precision = "auto"`: a sweep in float32, then float64 for the scenarios whose float32
verdict cannot be trusted.

A float32 run is trusted where every quantity a verdict compares with a threshold is far
from it: the largest pitch from the fall angle, the final pitch and pitch rate from the
balance band, the pendulum's largest angle from its range; `MARGIN` says how far. Near a
threshold, or where float32 diverged, or (a grid) where a neighbour's verdict differs,
the scenario runs again in float64 and its float64 numbers replace the float32 ones.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jaxchair.studies.spec import SweepSpec

MARGIN = 0.1
"""Relative distance to a threshold inside which a float32 verdict is checked in float64:
10 %. On the 121 x 71 stability grid at T = 20 s, float32 and float64 differ in the largest
pitch of upright runs by at most 0.32 % of the fall angle, but HSMC has near-misses whose
pitch peaks 2.2 % below it (docs/sweeps.md, "Mixed precision"). A fall's largest pitch is
the fall angle itself, so every float32 fall is checked."""


GRID_VERDICTS = ("fell", "balanced", "pendulum_overrun")
"""The verdicts a grid neighbour is compared in (a divergence is a fall)."""


def _near(value: np.ndarray, threshold: float) -> np.ndarray:
    return np.abs(np.abs(value) - threshold) <= MARGIN * threshold


def untrusted(spec: SweepSpec, metrics: dict[str, np.ndarray]) -> np.ndarray:
    """Which scenarios' float32 `metrics` (flat, one controller) need a float64 run."""
    c = spec.config
    fell = metrics["fell"]
    flags = _near(metrics["max_abs_theta_b"], c.theta_fall) | metrics["diverged"]
    # The balance band matters only where the run did not fall.
    band = _near(metrics["final_theta_b"], c.balance_theta_b) | _near(
        metrics["final_dtheta_b"], c.balance_dtheta_b
    )
    flags |= ~fell & band
    flags |= _near(metrics["max_abs_theta_p"], c.theta_p_max)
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

    `run(controller, points)` computes float64 metrics of the given scenarios, whose
    `points` carry each one's flat index (its noise key)."""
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
