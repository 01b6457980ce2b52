"""Boundaries by bisection: the bracket logic on known indicators, agreement with a fine grid
sweep on one pair of axes (θ_b0 lines x Δm_b search), the dataset, the overlay, bad input."""

from __future__ import annotations

import functools
import math

import matplotlib.pyplot as plt
import numpy as np
import pytest

import jaxchair as jc
from jaxchair.studies.boundary import bisection_steps, grid_equivalent_points

# The tests against simulations (a boundary and a fine grid per case) are `slow`; the
# bisection on known indicators and the refusals run in the quick loop.

# -- the bracket / bisection logic on a known indicator -------------------------------------

# Per line: balanced iff x in [a, b] U [c, d] (NaN: no such interval). Search range [0, 10].
INTERVALS = np.array(
    [
        [1.3, 2.9, 6.05, 8.71],  # two intervals: four transitions
        [0.0, 4.44, np.nan, np.nan],  # balanced from the range's start: one transition
        [np.nan, np.nan, np.nan, np.nan],  # never balanced: none
        [3.3, 10.0, np.nan, np.nan],  # balanced to the range's end: one transition
        [0.5, 1.7, 2.6, 9.1],  # a gap of 0.9 kg, wider than the coarse spacing
    ]
)
EXPECTED = [[1.3, 2.9, 6.05, 8.71], [4.44], [], [3.3], [0.5, 1.7, 2.6, 9.1]]
# `balanced` just below each transition: off before an interval's start, on before its end
EXPECTED_BELOW = [[False, True, False, True], [True], [], [False], [False, True, False, True]]


def indicator(intervals: np.ndarray):
    calls = []

    def evaluate(line: np.ndarray, s: np.ndarray) -> np.ndarray:
        calls.append(len(s))
        a, b, c, d = (intervals[line, i] for i in range(4))
        return ((a <= s) & (s <= b)) | ((c <= s) & (s <= d))

    return evaluate, calls


@pytest.mark.parametrize("tol", [0.1, 1e-3, 1e-6])
@pytest.mark.parametrize("coarse", [21, 41])
def test_bisection_finds_every_transition_to_tol(tol, coarse):
    evaluate, calls = indicator(INTERVALS)
    values = np.linspace(0.0, 10.0, coarse)
    tr = jc.studies.boundary.locate_transitions(evaluate, values, tol, len(INTERVALS))
    assert tr.count.tolist() == [len(e) for e in EXPECTED]
    assert tr.lower.shape == (len(INTERVALS), 4)
    for i, expected in enumerate(EXPECTED):
        n = len(expected)
        assert np.all(tr.upper[i, :n] - tr.lower[i, :n] <= tol)
        assert np.all((tr.lower[i, :n] <= expected) & (np.asarray(expected) <= tr.upper[i, :n]))
        np.testing.assert_allclose(tr.boundary[i, :n], expected, atol=tol / 2)
        assert np.all(np.isnan(tr.lower[i, n:])) and not tr.below[i, n:].any()
        assert tr.below[i, :n].tolist() == EXPECTED_BELOW[i]
    # one coarse call, then one batched call per bisection step with every bracket
    steps = math.ceil(math.log2((10.0 / (coarse - 1)) / tol))
    assert tr.iterations == steps == bisection_steps(10.0 / (coarse - 1), tol)
    assert calls == [len(INTERVALS) * coarse] + [10] * steps
    assert tr.bisection_evaluations == 10 * steps
    assert tr.coarse_evaluations == len(INTERVALS) * coarse


def test_coarse_spacing_finer_than_tol_needs_no_bisection():
    evaluate, calls = indicator(INTERVALS)
    tr = jc.studies.boundary.locate_transitions(
        evaluate, np.linspace(0.0, 10.0, 101), 0.5, len(INTERVALS)
    )
    assert tr.iterations == 0 and len(calls) == 1
    assert tr.count.tolist() == [len(e) for e in EXPECTED]


def test_feature_narrower_than_coarse_spacing_is_missed_and_edges_flagged():
    """The documented caveat: a balanced sliver between two coarse points is invisible; a
    feature that covers a single coarse point, or a count change between lines, is flagged."""
    intervals = np.array(
        [
            [2.1, 2.3, 5.2, 8.8],  # sliver [2.1, 2.3] between coarse points 2 and 3: missed
            [4.0, 6.0, np.nan, np.nan],  # wide: found, not flagged on its own
            [4.0, 6.0, np.nan, np.nan],
            [4.0, 6.0, np.nan, np.nan],
            [4.8, 5.3, np.nan, np.nan],  # covers one coarse point (5): flagged
        ]
    )
    evaluate, _ = indicator(intervals)
    tr = jc.studies.boundary.locate_transitions(evaluate, np.arange(11.0), 0.01, len(intervals))
    assert tr.count.tolist() == [2, 2, 2, 2, 2]
    np.testing.assert_allclose(tr.boundary[0], [5.2, 8.8], atol=0.005)  # sliver missed
    np.testing.assert_allclose(tr.boundary[4], [4.8, 5.3], atol=0.005)
    assert tr.may_have_missed.tolist() == [False, False, False, False, True]
    # a count change between neighbouring lines flags both (here on a 2 x 2 grid of lines)
    rows = np.array([[4.0, 6.0, np.nan, np.nan]] * 3 + [[np.nan] * 4])
    evaluate, _ = indicator(rows)
    tr = jc.studies.boundary.locate_transitions(
        evaluate, np.arange(11.0), 0.01, 4, line_shape=(2, 2)
    )
    assert tr.may_have_missed.tolist() == [False, True, True, True]


# -- against a fine grid sweep: θ_b0 lines x Δm_b search ----------------------------------------

LO, HI, COARSE, TOL, FINE = -30.0, 40.0, 15, 0.5, 0.25  # coarse 5 kg; fine grid 0.25 kg
CASES = {
    # conventional + HSMC at T = 5 s: one balanced interval per line (two transitions)
    "hsmc": ("hsmc", jc.GridAxis("theta_b0", -0.6, 0.6, 7)),
    # pendulum + QSMC: at θ_b0 = 0.2 the balanced set is two intervals
    "qsmc": ("qsmc", jc.GridAxis("theta_b0", 0.0, 0.3, 4)),
}


def spec_for(controller: str, lines: jc.GridAxis, count: int) -> jc.SweepSpec:
    return jc.SweepSpec(
        controllers=(controller,),
        grid=(lines, jc.GridAxis("delta_m_b", LO, HI, count)),
        fixed={"omega_d": 10.0},
        config=jc.SimConfig(T=5.0),
    )


@functools.cache
def computed(name: str):
    """(controller, boundary dataset, fine grid sweep) of a case, computed once."""
    controller, lines = CASES[name]
    boundary = jc.find_boundary(spec_for(controller, lines, COARSE), "delta_m_b", TOL)
    fine = jc.run_sweep(spec_for(controller, lines, round((HI - LO) / FINE) + 1), progress=False)
    return controller, boundary, fine


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    return computed(request.param)


@pytest.mark.slow
def test_bisection_boundary_agrees_with_fine_grid(case):
    controller, boundary, fine = case
    grid = jc.studies.boundary.sweep_transitions(fine, "delta_m_b", controller)
    found = boundary["n_transitions"].sel(controller=controller).values
    assert found.tolist() == grid.count.tolist()
    assert found.sum() >= len(found)  # the example has a boundary on every line
    b = boundary["boundary"].sel(controller=controller).values
    for i, n in enumerate(found):
        np.testing.assert_allclose(b[i, :n], grid.boundary[i, :n], atol=TOL / 2 + FINE / 2)
    width = boundary["boundary_upper"] - boundary["boundary_lower"]
    assert float(width.max()) <= TOL
    report = jc.studies.boundary.compare_to_sweep(boundary, fine, controller)
    assert report["lines_count_differs"] == 0
    assert report["max_abs_difference"] <= TOL / 2 + FINE / 2 == report["resolution"]
    assert report["differences_over_resolution"] == 0
    assert report["sweep_points_checked"] > 0.95 * fine["balanced"].size
    assert report["sweep_points_disagreeing"] == 0
    assert report["examples"] == {"over_resolution": [], "disagreeing": []}


@pytest.mark.slow
def test_tracking_boundary_agrees_with_fine_grid():
    """`verdict="tracking"` bisects SPEC's tracking, and agrees with the same fine grid."""
    controller, lines = CASES["hsmc"]
    _, _, fine = computed("hsmc")
    spec = spec_for(controller, lines, COARSE)
    boundary = jc.find_boundary(spec, "delta_m_b", TOL, verdict="tracking")
    assert boundary.attrs["verdict"] == "tracking"
    assert "tracking_below" in boundary and "balanced_below" not in boundary
    grid = jc.studies.boundary.sweep_transitions(fine, "delta_m_b", controller, "tracking")
    found = boundary["n_transitions"].sel(controller=controller).values
    assert found.tolist() == grid.count.tolist() and found.sum() > 0
    report = jc.studies.boundary.compare_to_sweep(boundary, fine, controller)
    assert report["lines_count_differs"] == 0
    assert report["sweep_points_disagreeing"] == 0
    assert not (fine["tracking"] & ~fine["balanced"]).any()
    with pytest.raises(ValueError, match="verdict 'upright' is not one of balanced, tracking"):
        jc.find_boundary(spec, "delta_m_b", TOL, verdict="upright")


@pytest.mark.slow
def test_qsmc_example_has_a_line_with_two_balanced_intervals():
    _, boundary, _ = computed("qsmc")
    line = boundary.sel(controller="qsmc").sel(theta_b0=0.2, method="nearest")
    assert int(line["n_transitions"]) == 3
    assert line["balanced_below"].values.tolist() == [True, False, True]  # on, off, on, off
    assert bool(line["balanced"].isel(delta_m_b=0))


@pytest.mark.slow
def test_far_fewer_simulations_than_the_equal_resolution_grid(case):
    controller, boundary, _ = case
    attrs = boundary.attrs
    n_lines = boundary.sizes["theta_b0"]
    steps = bisection_steps(5.0, TOL)
    n_brackets = int(boundary["n_transitions"].sum())
    assert attrs["bisection_iterations"] == steps == 4
    assert attrs["n_simulations_coarse"] == n_lines * COARSE
    assert attrs["n_simulations_bisection"] == n_brackets * steps
    assert attrs["n_simulations"] == n_lines * COARSE + n_brackets * steps
    assert attrs["grid_equivalent_simulations"] == n_lines * 141
    assert attrs["n_simulations"] < attrs["grid_equivalent_simulations"] / 4


@pytest.mark.slow
def test_dataset_holds_the_coarse_sweep_and_round_trips(case, tmp_path):
    controller, boundary, _ = case
    assert boundary["boundary"].dims == ("controller", "theta_b0", "transition")
    assert boundary["balanced"].dims == ("controller", "theta_b0", "delta_m_b")
    assert boundary["boundary"].attrs["units"] == "kg"
    assert jc.studies.sweep.spec_of(boundary).grid[1].count == COARSE
    assert boundary.attrs["search_axis"] == "delta_m_b" and boundary.attrs["tol"] == TOL
    path = tmp_path / "boundary.nc"
    jc.save_dataset(boundary, path)
    back = jc.load_dataset(path)
    for name in ("boundary", "boundary_lower", "balanced_below", "n_transitions"):
        np.testing.assert_array_equal(back[name].values, boundary[name].values, err_msg=name)
    assert back["balanced_below"].dtype == bool
    assert back.attrs["n_simulations"] == boundary.attrs["n_simulations"]


@pytest.mark.slow
@pytest.mark.parametrize(("x", "y"), [(None, None), ("delta_m_b", "theta_b0")])
def test_overlay_draws_the_boundary_on_the_map(case, tmp_path, x, y):
    controller, boundary, fine = case
    fig = jc.plotting.plot_boundary_map(boundary, fine, x=x, y=y, path=tmp_path / "map.png")
    assert (tmp_path / "map.png").stat().st_size > 0
    drawn = [line for line in fig.axes[0].lines if line.get_label().startswith("boundary")]
    points = np.concatenate([np.column_stack(line.get_data()) for line in drawn])
    b = boundary["boundary"].sel(controller=controller)
    theta = np.broadcast_to(boundary["theta_b0"].values[:, None], b.shape)
    keep = np.isfinite(b.values)
    expected = np.column_stack([theta[keep], b.values[keep]])
    if x == "delta_m_b":
        expected = expected[:, ::-1]
    key = np.lexsort(points.T)
    np.testing.assert_allclose(points[key], expected[np.lexsort(expected.T)])
    plt.close(fig)


# -- bad input ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("tol", "message"),
    [(0.0, "tol must be > 0"), (-0.1, "tol must be > 0"), (math.nan, "finite"), ("1", "finite")],
)
def test_bad_tol_is_refused(tol, message):
    spec = spec_for("hsmc", jc.GridAxis("theta_b0", 0.0, 0.1, 2), COARSE)
    with pytest.raises(ValueError, match=message):
        jc.find_boundary(spec, "delta_m_b", tol)
    evaluate, _ = indicator(INTERVALS)
    with pytest.raises(ValueError, match=message):
        jc.studies.boundary.locate_transitions(evaluate, np.arange(3.0), tol, len(INTERVALS))


@pytest.mark.parametrize(
    ("grid", "search", "message"),
    [
        ((("theta_b0", 0.0, 0.1, 2), ("delta_m_b", 1.0, 1.0, 1)), "delta_m_b", "start < stop"),
        ((("theta_b0", 0.0, 0.1, 2), ("delta_m_b", 0.0, 1.0, 1)), "delta_m_b", "count 1"),
        ((("theta_b0", 0.0, 0.1, 2), ("delta_m_b", 5.0, 1.0, 3)), "delta_m_b", "stop 1.0 < start"),
        ((("theta_b0", 0.0, 0.1, 2), ("delta_m_b", 0.0, 1.0, 3)), "omega_d", "'omega_d' is not a"),
        ((("theta_b0", 0.0, 0.1, 2), ("delta_m_b", 0.0, 1.0, 3)), "nope", "grid axes: theta_b0"),
    ],
)
def test_bad_search_axis_is_refused(grid, search, message):
    with pytest.raises(ValueError, match=message):
        spec = jc.SweepSpec(
            controllers=("hsmc",),
            grid=tuple(jc.GridAxis(*g) for g in grid),
            config=jc.SimConfig(T=0.01),
        )
        jc.find_boundary(spec, search, 0.1)


def test_random_design_and_bad_coarse_values_are_refused():
    spec = jc.SweepSpec(
        controllers=("hsmc",), random=(jc.RandomAxis("delta_m_b", "uniform", 0, 1),), samples=4
    )
    with pytest.raises(ValueError, match="needs a grid spec"):
        jc.find_boundary(spec, "delta_m_b", 0.1)
    evaluate, _ = indicator(INTERVALS)
    with pytest.raises(ValueError, match="increasing"):
        jc.studies.boundary.locate_transitions(
            evaluate, np.array([0.0, 2.0, 1.0]), 0.1, len(INTERVALS)
        )


def test_grid_equivalent_counts_the_equal_resolution_grid():
    axis = jc.GridAxis("delta_m_b", -30.0, 40.0, 36)
    assert grid_equivalent_points(axis, 0.1) == 701
    assert grid_equivalent_points(axis, 0.5) == 141
