"""Sizes judged from the counts: a sweep or a sensitivity design too large for memory (or
for an explicit design) is refused in one line before a single point is drawn, and the
refusal itself stays small in memory.

The machine's memory is pinned (`physical_memory_bytes`) so that every refusal here is
the same on any machine, and no test can start a run of 10^9 scenarios where memory is
large.
"""

from __future__ import annotations

import resource
import tracemalloc

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jaxchair as jc
import jaxchair._validate as validate
from jaxchair.cli import main
from jaxchair.studies import sweep as sweep_module
from jaxchair.studies.engine import results_bytes
from jaxchair.studies.sensitivity import MIN_SAMPLES, SensitivitySpec
from jaxchair.studies.spec import MAX_POINT_VALUES, MAX_POINTS

MACHINE = 16 * 2**30
"""The memory every test here pretends the machine has."""
PEAK_LIMIT = 200 * 2**20
"""A refusal may take this much memory at most (the 14142^2 grid once peaked at 5 GB)."""


@pytest.fixture(autouse=True)
def _pinned_machine(monkeypatch):
    monkeypatch.setattr(validate, "physical_memory_bytes", lambda: MACHINE)

    original = sweep_module.sample_points

    def drawn(spec):  # a refusal that draws the points has allocated them already
        if spec.n_points > 1000:  # (a sensitivity spec draws its ranges' two corners)
            raise AssertionError(f"the points of {spec.n_points} scenarios were drawn")
        return original(spec)

    monkeypatch.setattr(sweep_module, "sample_points", drawn)


def _max_rss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["sweep", "--theta-b0", "0:0.1:14142", "--delta-m-b", "0:1:14142"], "14142 x 14142 grid"),
        (["sweep", "--theta-b0", "0:0.1:44000", "--delta-m-b", "0:1:44000"], "44000 x 44000 grid"),
        (["sweep", "--random", "theta_b0=uniform:0:1", "--samples", "300000000"], "random"),
        (["sweep", "--random", "theta_b0=lhs:0:1", "--samples", "300000000"], "random"),
        (["boundary", "--theta-b0", "0:0.1:44000", "--delta-m-b", "0:1:44000"], "44000 x 44000"),
        (
            ["sensitivity", "--range", "delta_m_b=-30:40", "--range", "theta_b0=0:0.2"]
            + ["--samples", "33554432"],
            "at most samples = 65536 with 2 range(s)",
        ),
    ],
)
def test_too_large_is_refused_from_the_counts_in_little_memory(capsys, tmp_path, argv, needle):
    if argv[0] == "boundary":
        argv = [*argv, "--search", "delta_m_b", "--tol", "0.5"]
    rss = _max_rss()
    tracemalloc.start()
    try:
        code = main([*argv, "--T", "0.01", "--out", str(tmp_path / "out")])
        _, peak = tracemalloc.get_traced_memory()  # NumPy's allocations are traced
    finally:
        tracemalloc.stop()
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
    assert peak < PEAK_LIMIT and _max_rss() - rss < PEAK_LIMIT, (peak, _max_rss() - rss)
    assert not (tmp_path / "out").exists()


# Designs whose results (points, metrics, the dataset's copy) are larger than 3/4 of MACHINE.
designs = st.one_of(
    st.lists(st.integers(2, 60000), min_size=1, max_size=3).map(
        lambda counts: {
            "grid": tuple(
                jc.GridAxis(n, 0.0, 1.0, c)
                for n, c in zip(("theta_b0", "omega_d", "delta_m_b"), counts, strict=False)
            )
        }
    ),
    st.builds(
        lambda n, dist: {
            "random": (jc.RandomAxis("theta_b0", dist, 0.0, 1.0),),
            "samples": n,
        },
        st.integers(10**6, MAX_POINTS),
        st.sampled_from(["uniform", "normal", "lhs"]),
    ),
)


@given(
    design=designs, controllers=st.sampled_from([("hsmc",), ("hsmc", "qsmc", "lqr_cm", "lqr_pm")])
)
def test_run_sweep_refuses_before_drawing_any_point(design, controllers):
    try:
        spec = jc.SweepSpec(controllers=controllers, **design)
    except ValueError as exc:  # a grid past MAX_POINTS: refused by the spec itself
        assert "at most" in str(exc)
        return
    if results_bytes(spec) <= validate.MEMORY_FRACTION * MACHINE:
        return  # it fits: a real sweep, not this test's business
    with pytest.raises(validate.InputError, match="would need about .* GiB of memory"):
        jc.run_sweep(spec, progress=False)


@given(
    d=st.integers(1, 6),
    power=st.integers(3, 28),
    second_order=st.booleans(),
)
def test_a_sensitivity_design_too_large_is_refused_with_the_largest_that_fits(
    d, power, second_order
):
    names = ("theta_b0", "delta_m_b", "omega_d", "l", "tau_w_max", "motor_lag")[:d]
    ranges = {n: (0.1, 0.2) for n in names}
    block = 2 * d + 2 if second_order else d + 2
    try:
        spec = SensitivitySpec(ranges, samples=2**power, second_order=second_order)
    except ValueError as exc:
        assert 2**power * block * d > MAX_POINT_VALUES
        text = str(exc)
        assert f"samples = {2**power}" in text and str(MAX_POINT_VALUES) in text, text
        if "at most samples = " in text:  # the largest that fits is accepted, twice it not
            largest = int(text.split("at most samples = ")[1].split()[0])
            assert largest >= MIN_SAMPLES
            SensitivitySpec(ranges, samples=largest, second_order=second_order)
            with pytest.raises(ValueError, match="at most samples"):
                SensitivitySpec(ranges, samples=2 * largest, second_order=second_order)
        return
    assert spec.n_runs * d <= MAX_POINT_VALUES


def test_an_explicit_design_too_large_is_refused_before_it_is_copied():
    """A NumPy column of 10^8 values (a view: no memory here) was copied into a list of
    10^8 Python floats before the count was checked."""
    column = np.broadcast_to(np.float64(0.1), (10**8,))
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=f"more than {MAX_POINT_VALUES} values in all"):
            jc.SweepSpec(controllers=("hsmc",), points={"theta_b0": column})
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 2**20, peak
