"""The tuning maps and the comparison grid show `tracking` beside `balanced`, as the
stability map does, and draw a dataset from before the verdict as they did.

The datasets are made from chosen verdicts and torques (`to_dataset`): nothing compiles.
"""

from __future__ import annotations

import types

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest

import jaxchair as jc
from jaxchair.plotting import (
    TUNING_OUTCOMES,
    TUNING_TRACKING_OUTCOMES,
    limit_outcome_codes,
    plot_outcome_grid,
    plot_tuning_maps,
)
from jaxchair.sim._metrics import METRIC_FLAG_MEANINGS, METRIC_NAMES
from jaxchair.studies.sweep import sample_points, to_dataset

matplotlib.use("Agg")

LIMITS = types.SimpleNamespace(tau_w_max=10.0, tau_p_max=5.0)
# Per scenario: tracking within limits, balanced not tracking, tracking over the wheel
# limit, balanced over the pendulum limit, upright, overrun, fell, diverged.
TRACKING = np.array([1, 0, 1, 0, 0, 0, 0, 0], bool)
BALANCED = np.array([1, 1, 1, 1, 0, 0, 0, 0], bool)
TAU_W = np.array([1.0, 1.0, 20.0, 1.0, 1.0, 1.0, 1.0, 1.0])
TAU_P = np.array([1.0, 1.0, 1.0, 9.0, 1.0, 1.0, 1.0, 1.0])
OVERRUN = np.arange(8) == 5
FELL = np.arange(8) >= 6
DIVERGED = np.arange(8) == 7


def dataset(tracking: bool = True):
    spec = jc.SweepSpec(
        controllers=("qsmc",),
        grid=(jc.GridAxis("theta_b0", -0.2, 0.2, 4), jc.GridAxis("delta_m_b", -10.0, 10.0, 2)),
        config=jc.SimConfig(T=0.05),
    )
    rng = np.random.default_rng(0)
    n = spec.n_points
    m = {k: rng.random(n) for k in METRIC_NAMES if k not in METRIC_FLAG_MEANINGS}
    m.update(
        tracking=TRACKING,
        balanced=BALANCED,
        pendulum_overrun=OVERRUN,
        fell=FELL,
        diverged=DIVERGED,
        invalid_input=np.zeros(n, bool),
        peak_abs_tau_w=TAU_W,
        peak_abs_tau_p=TAU_P,
    )
    ds = to_dataset(spec, sample_points(spec), {"qsmc": m}, {})
    return ds if tracking else ds.drop_vars("tracking")


def codes(ds, tracking: bool) -> list[int]:
    found = limit_outcome_codes(ds, LIMITS.tau_w_max, LIMITS.tau_p_max, tracking)
    return [int(c) for c in found.values.ravel()]


def test_tracking_splits_balanced_within_limits_only():
    ds = dataset()
    assert codes(ds, tracking=False) == [0, 0, 1, 1, 2, 3, 4, 5]  # as before the verdict
    assert codes(ds, tracking=True) == [0, 1, 2, 2, 3, 4, 5, 6]
    assert TUNING_TRACKING_OUTCOMES[0] == "tracking within limits"
    assert TUNING_TRACKING_OUTCOMES[2:] == TUNING_OUTCOMES[1:]


def _legend(fig) -> list[str]:
    (legend,) = fig.legends
    return [t.get_text() for t in legend.get_texts()]


@pytest.mark.parametrize("tracking", [True, False])
def test_the_tuning_maps_show_tracking_beside_balanced(tracking):
    ds = dataset(tracking)
    fig = plot_tuning_maps({"paper": ds, "tuned": ds}, LIMITS)
    assert fig.number in plt.get_fignums()  # pyplot's: a notebook shows it inline
    fig.canvas.draw()
    title = fig.axes[0].get_title()
    assert title.startswith("paper: 25.0 % balanced within limits"), title
    assert ("12.5 % tracking within limits" in title) == tracking, title
    assert _legend(fig) == list(TUNING_TRACKING_OUTCOMES if tracking else TUNING_OUTCOMES)
    width, height = fig.bbox.width, fig.bbox.height
    for artist in (fig._suptitle, *fig.legends):
        box = artist.get_window_extent(fig.canvas.get_renderer())
        assert box.x0 >= 0 and box.y0 >= 0 and box.x1 <= width and box.y1 <= height
    plt.close(fig)


@pytest.mark.parametrize("tracking", [True, False])
def test_the_outcome_grid_shows_tracking_beside_balanced(tracking):
    ds = dataset(tracking)
    fig = plot_outcome_grid({"paper": {"ideal": ds, "noisy": None}}, 10.0, 5.0, title="t")
    assert _legend(fig) == list(TUNING_TRACKING_OUTCOMES if tracking else TUNING_OUTCOMES)
    notes = [t.get_text() for t in fig.axes[0].texts]
    # Of all runs, as `balanced`; "within limits" counts the balanced ones.
    tracks = "25% tracking, " if tracking else ""
    expected = f"50% balanced, {tracks}25% within limits"
    assert expected in notes, notes
    plt.close(fig)
