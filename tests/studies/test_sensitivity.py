"""Sensitivity analysis: SALib's Sobol' indices around the sweep engine.

The wiring (design, order of the runs, analysis) is checked against the Ishigami function's
analytic indices with the evaluator swapped for it (no simulation); the engine path against
a parameter that cannot matter (m_p on the conventional chair); the folder against a kill.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jaxchair as jc
from jaxchair.io._files import to_jsonable
from jaxchair.sim._metrics import METRIC_NAMES
from jaxchair.studies import sensitivity as sens
from jaxchair.studies.spec import MAX_POINT_VALUES, SweepSpec
from jaxchair.studies.sweep import sample_points, to_dataset
from tests.studies.test_sweep import env_with, kill_mid_run

# -- Ishigami: known indices, no simulation -----------------------------------------------

ISHIGAMI_A, ISHIGAMI_B = 7.0, 0.1
# Three inputs uniform on [-π, π], by names the sweep knows (the evaluator ignores meaning).
ISHIGAMI_NAMES = ("theta_b0", "omega_d", "delta_m_b")


def ishigami_exact() -> tuple[np.ndarray, np.ndarray, float]:
    """Analytic S1, ST and S13 of f = sin x1 + a sin² x2 + b x3⁴ sin x1 (Ishigami and Homma
    1990; the variances as in Sobol' and Levitan 1999)."""
    a, b, pi = ISHIGAMI_A, ISHIGAMI_B, math.pi
    v1 = 0.5 * (1 + b * pi**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * pi**8 * (1 / 18 - 1 / 50)
    var = v1 + v2 + v13
    return np.array([v1, v2, 0.0]) / var, np.array([v1 + v13, v2, v13]) / var, v13 / var


def ishigami(spec: SweepSpec):
    """The evaluator swapped in: every metric of every controller is Ishigami's f."""
    points = sample_points(spec)
    x1, x2, x3 = (points[n] for n in ISHIGAMI_NAMES)
    y = np.sin(x1) + ISHIGAMI_A * np.sin(x2) ** 2 + ISHIGAMI_B * x3**4 * np.sin(x1)
    metrics = {c: dict.fromkeys(METRIC_NAMES, y) for c in spec.controllers}
    return to_dataset(spec, points, metrics, attrs={})


def run_ishigami(**options):
    ranges = dict.fromkeys(ISHIGAMI_NAMES, (-math.pi, math.pi))
    options = {"controllers": ("hsmc",), "outputs": ("energy_w",), **options}
    return jc.sensitivity(ranges, evaluate=ishigami, **options)


def test_ishigami_indices_are_the_analytic_ones():
    result = run_ishigami(samples=1024)
    s1, st_, _ = ishigami_exact()
    got = result.indices["hsmc"]["energy_w"]
    for i, name in enumerate(ISHIGAMI_NAMES):
        for key, exact in (("S1", s1[i]), ("ST", st_[i])):
            estimate, conf = got[name][key], got[name][f"{key}_conf"]
            assert abs(estimate - exact) < 0.03, (name, key, estimate, exact)
            assert abs(estimate - exact) < conf, (name, key, estimate, exact, conf)
    assert result.outputs["hsmc"]["energy_w"]["blocks"] == 1024
    # The runs in SALib's order, labelled: A, AB_x1..x3, B per block.
    ds = result.dataset
    assert ds.sizes["sample"] == 1024 * 5
    assert list(ds["role"].values[:5]) == ["A", *[f"AB_{n}" for n in ISHIGAMI_NAMES], "B"]
    assert (ds["block"].values[:5] == 0).all() and (ds["block"].values[5:10] == 1).all()


def test_ishigami_second_order_index():
    result = run_ishigami(samples=1024, second_order=True)
    _, _, s13 = ishigami_exact()
    got = result.indices["hsmc"]["energy_w"]
    assert result.spec.n_runs == 1024 * 8
    assert abs(got["theta_b0"]["S2"]["delta_m_b"] - s13) < 0.06
    assert got["theta_b0"]["S2"]["delta_m_b"] == got["delta_m_b"]["S2"]["theta_b0"]
    assert abs(got["theta_b0"]["S2"]["omega_d"]) < 0.06


def test_same_seed_same_design_and_indices():
    a, b = run_ishigami(samples=64, seed=3), run_ishigami(samples=64, seed=3)
    assert a.indices == b.indices
    np.testing.assert_array_equal(a.dataset["theta_b0"].values, b.dataset["theta_b0"].values)
    c = run_ishigami(samples=64, seed=4)
    assert not np.array_equal(a.dataset["theta_b0"].values, c.dataset["theta_b0"].values)


def test_indices_dataset_and_json_layout(tmp_path):
    result = run_ishigami(samples=16, out=tmp_path / "a")
    ds = result.to_dataset()
    assert ds["ST"].dims == ("controller", "output", "input")
    assert list(ds["input"].values) == list(ISHIGAMI_NAMES)
    doc = json.loads((tmp_path / "a" / "indices.json").read_text())
    assert set(doc) == {"hsmc"} and set(doc["hsmc"]) == {"energy_w"}
    assert set(doc["hsmc"]["energy_w"]) == set(ISHIGAMI_NAMES)
    assert set(doc["hsmc"]["energy_w"]["omega_d"]) == {"S1", "S1_conf", "ST", "ST_conf"}
    analysis = json.loads((tmp_path / "a" / "analysis.json").read_text())
    assert analysis["problem"]["names"] == list(ISHIGAMI_NAMES)
    assert analysis["runs_per_controller"] == 16 * 5
    assert (tmp_path / "a" / "sensitivity_hsmc.png").stat().st_size > 1000
    assert sens.load_indices(tmp_path / "a") == doc


# -- non-smooth outputs and conditioning --------------------------------------------------


def _spec(**options) -> sens.SensitivitySpec:
    return sens.SensitivitySpec({"theta_b0": (0.0, 0.1), "delta_m_b": (0.0, 1.0)}, **options)


def test_conditioning_uses_whole_balanced_blocks():
    spec = _spec(samples=16, condition="balanced", outputs=("energy_w",))
    rng = np.random.default_rng(0)
    y = rng.normal(size=spec.n_runs)
    balanced = np.ones(spec.n_runs, dtype=bool)
    balanced[[0, 5, 17]] = False  # in blocks 0, 1 and 4 (of 4 runs each: A, AB_1, AB_2, B)
    _, info = sens.analyze_output(spec, y, balanced)
    assert info["blocks"] == 16 - len({0 // 4, 5 // 4, 17 // 4})
    assert info["runs"] == info["blocks"] * spec.block
    unconditioned, info = sens.analyze_output(_spec(samples=16), y, balanced)
    assert info["blocks"] == 16 and info["note"] is None


def test_too_few_balanced_blocks_or_a_constant_output_are_undefined():
    spec = _spec(samples=16, condition="balanced")
    balanced = np.zeros(spec.n_runs, dtype=bool)
    balanced[: 4 * spec.block] = True  # 4 blocks balance throughout, < MIN_BLOCKS
    indices, info = sens.analyze_output(spec, np.arange(spec.n_runs, dtype=float), balanced)
    assert info["blocks"] == 4 and "only 4 of 16 blocks" in info["note"]
    assert all(math.isnan(v) for entry in indices.values() for v in entry.values())
    indices, info = sens.analyze_output(_spec(samples=16), np.ones(_spec(samples=16).n_runs))
    assert "does not vary" in info["note"]
    assert all(math.isnan(entry["ST"]) for entry in indices.values())


def test_non_finite_outputs_drop_their_blocks():
    spec = _spec(samples=16)
    y = np.random.default_rng(1).normal(size=spec.n_runs)
    y[[2, 3, 40]] = np.nan  # blocks 0 and 10 (t_fall of runs that never fell)
    _, info = sens.analyze_output(spec, y)
    assert info["blocks"] == 14 and info["note"] is None


def test_indicator_indices_are_those_of_the_probability():
    """`balanced` depends on x1 alone: S1 = ST = 1 for x1, 0 for x2 (the indicator's own
    variance p(1 - p) is all x1's)."""

    def step(spec):
        points = sample_points(spec)
        flag = points["theta_b0"] > 0.05
        metrics = {c: dict.fromkeys(METRIC_NAMES, flag) for c in spec.controllers}
        return to_dataset(spec, points, metrics, attrs={})

    spec = _spec(samples=256, settings={"controllers": ("hsmc",)})
    result = sens.sensitivity(spec, evaluate=step)
    got = result.indices["hsmc"]["balanced"]
    assert got["theta_b0"]["ST"] == pytest.approx(1.0, abs=0.05)
    assert got["delta_m_b"]["ST"] == 0.0 and got["delta_m_b"]["S1"] == 0.0
    assert result.outputs["hsmc"]["balanced"]["mean"] == pytest.approx(0.5, abs=0.05)


# -- the spec -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"ranges": {"colour": (0, 1)}}, "unknown range 'colour'"),
        ({"ranges": {"l": (0.3, 0.3)}}, "LOW must be < HIGH"),
        ({"ranges": {"l": (0.3, 0.2)}}, "LOW must be < HIGH"),
        ({"ranges": {"l": (0.2, float("inf"))}}, "must be finite"),
        ({"ranges": {}}, "at least one Range"),
        ({"ranges": [sens.Range("l", 0.2, 0.3)] * 2}, "'l' given twice"),
        ({"samples": 4}, "power of 2 and at least 8"),
        ({"samples": 24}, "power of 2"),
        ({"outputs": ("balanced", "speed")}, "output 'speed' is not a metric"),
        ({"outputs": ()}, "give each metric once"),
        ({"condition": "fell"}, "must be one of balanced"),
        ({"conf_level": 1.0}, "conf_level must be in (0, 1)"),
        ({"settings": {"grid": ()}}, "'grid' is the sweep's design"),
        ({"settings": {"colour": 1}}, "unknown setting 'colour'"),
        ({"settings": {"fixed": {"l": 0.3}}}, "'l' is both swept and fixed"),
        ({"ranges": {"m_w": (-1.0, 1.0)}}, "PhysicalParams.m_w"),
        ({"ranges": {"noise_theta_b": (-0.1, 0.1)}}, "noise_theta_b"),
        ({"settings": {"controllers": ("hsmc", "qsmc")}, "ranges": {"rho1": (0, 1)}}, "rho1"),
    ],
)
def test_spec_refuses_in_one_line(kwargs, needle):
    kwargs = {"ranges": {"l": (0.25, 0.35)}, **kwargs}
    with pytest.raises(ValueError) as exc:
        sens.SensitivitySpec(**kwargs)
    assert needle in str(exc.value) and "\n" not in str(exc.value), str(exc.value)


SPEC_FIELDS = [f for f in sens.SensitivitySpec.__dataclass_fields__ if f != "ranges"]
hostile = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
    st.sampled_from(["balanced", "energy_w", "hsmc", 8, 16, 0.5, (0.0, 1.0), {"l": 0.3}]),
    st.lists(st.sampled_from(["balanced", "energy_w", "qsmc", 1, None]), max_size=3),
    st.dictionaries(st.sampled_from(["controllers", "fixed", "T", "grid"]), st.none(), max_size=2),
)
range_values = st.one_of(
    st.tuples(hostile, hostile),
    st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    hostile,
)


@given(
    st.dictionaries(st.sampled_from(["l", "m_p", "theta_b0", "x", "c1"]), range_values),
    st.dictionaries(st.sampled_from(SPEC_FIELDS), hostile, max_size=3),
)
def test_hostile_specs_are_accepted_with_their_types_or_refused(ranges, kwargs):
    try:
        spec = sens.SensitivitySpec(ranges, **kwargs)
    except ValueError as exc:
        assert str(exc).strip() and "\n" not in str(exc)
        return
    assert all(type(r.low) is float and r.low < r.high for r in spec.ranges)
    assert type(spec.samples) is int and spec.samples >= sens.MIN_SAMPLES
    assert all(o in METRIC_NAMES for o in spec.outputs)
    assert type(spec.second_order) is bool and 0 < spec.conf_level < 1


# -- explicit points: the design a sweep runs ---------------------------------------------


def test_points_design_round_trips_and_is_sampled_as_given():
    spec = SweepSpec(
        controllers=("qsmc",), points={"theta_b0": [0.1, 0.2, 0.3], "l": np.array([0.3] * 3)}
    )
    assert spec.design == "points" and spec.axes == ("theta_b0", "l") and spec.n_points == 3
    again = SweepSpec.from_dict(json.loads(spec.to_json()))
    assert again == spec and again.to_json() == spec.to_json()
    np.testing.assert_array_equal(sample_points(spec)["theta_b0"], [0.1, 0.2, 0.3])
    # A grid or random spec's document (and so its folders' fingerprints) is as before.
    grid = SweepSpec(grid=(jc.GridAxis("theta_b0", 0, 1, 2),))
    assert "points" not in grid.to_dict()


@pytest.mark.parametrize(
    ("points", "extra", "needle"),
    [
        ({"theta_b0": [0.1], "l": [0.3, 0.3]}, {}, "as many values"),
        ({"theta_b0": []}, {}, "at least one value"),
        ({"theta_b0": [0.1, float("nan")]}, {}, "points.theta_b0[1]: must be finite"),
        ({"theta_b0": [True]}, {}, "must be a number"),
        ({"theta_b0": "0.1"}, {}, "must be a list"),
        ({"colour": [1.0]}, {}, "unknown axis 'colour'"),
        ({"theta_b0": [0.1]}, {"samples": 3}, "belong to a random design"),
        ({"theta_b0": [0.1]}, {"grid": (jc.GridAxis("l", 0.2, 0.3, 2),)}, "not both"),
        ({"theta_b0": [0.0] * (MAX_POINT_VALUES + 1)}, {}, "more than"),
    ],
)
def test_points_design_is_refused_in_one_line(points, extra, needle):
    with pytest.raises(ValueError) as exc:
        SweepSpec(points=points, **extra)
    assert needle in str(exc.value), str(exc.value)


# -- on the engine ------------------------------------------------------------------------

ENGINE_RANGES = {"delta_m_b": (-20.0, 20.0), "m_p": (10.0, 20.0), "theta_b0": (-0.3, 0.3)}
ENGINE_OPTIONS = {
    "samples": 8,
    "controllers": ("hsmc",),
    "outputs": ("max_abs_theta_b", "energy_w", "balanced"),
    "config": jc.SimConfig(T=0.5),
}


@pytest.fixture(scope="module")
def conventional(tmp_path_factory):
    out = tmp_path_factory.mktemp("sensitivity") / "cm"
    return sens.sensitivity(ENGINE_RANGES, out, progress=False, **ENGINE_OPTIONS), out


@pytest.mark.slow
def test_a_parameter_the_model_lacks_has_no_total_index(conventional):
    """m_p (the pendulum's mass) does not enter the conventional chair: its cross-samples
    repeat A's runs exactly, so its total index is 0 within its interval."""
    result, _ = conventional
    for output in ("max_abs_theta_b", "energy_w"):
        got = result.indices["hsmc"][output]
        assert abs(got["m_p"]["ST"]) <= got["m_p"]["ST_conf"] + 1e-12, got["m_p"]
        assert abs(got["m_p"]["S1"]) <= got["m_p"]["S1_conf"] + 1e-12, got["m_p"]
        assert got["delta_m_b"]["ST"] + got["theta_b0"]["ST"] > 0.5, got
    runs = result.dataset.sel(controller="hsmc")
    a = runs["energy_w"].values[runs["role"].values == "A"]
    ab = runs["energy_w"].values[runs["role"].values == "AB_m_p"]
    np.testing.assert_array_equal(a, ab)


@pytest.mark.slow
def test_resume_reuses_the_runs_for_other_outputs(conventional, monkeypatch):
    from jaxchair.studies.engine import Engine

    result, out = conventional

    def no_compute(*args, **kwargs):
        raise AssertionError("a resumed analysis of finished runs must not compute")

    monkeypatch.setattr(Engine, "run", no_compute)
    options = {**ENGINE_OPTIONS, "outputs": ("peak_abs_tau_w",), "condition": "balanced"}
    again = sens.sensitivity(ENGINE_RANGES, out, resume=True, progress=False, **options)
    assert set(again.indices["hsmc"]) == {"peak_abs_tau_w"}
    assert json.loads((out / "indices.json").read_text()) == to_jsonable(again.indices)
    assert "blocks balance throughout" in again.outputs["hsmc"]["peak_abs_tau_w"]["note"]
    with pytest.raises(ValueError, match="already holds a sensitivity analysis"):
        sens.sensitivity(ENGINE_RANGES, out, progress=False, **ENGINE_OPTIONS)
    with pytest.raises(ValueError, match="holds a different sweep"):
        sens.sensitivity(ENGINE_RANGES, out, resume=True, progress=False, seed=1, **options)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="notes.txt"):
        sens.sensitivity(ENGINE_RANGES, out, overwrite=True, progress=False, **ENGINE_OPTIONS)
    (out / "notes.txt").unlink()


@pytest.mark.slow
def test_resume_after_kill_gives_identical_indices(tmp_path):
    args = [
        "sensitivity",
        "--controllers",
        "qsmc",
        "--range",
        "theta_b0=-0.4:0.4",
        "--range",
        "delta_m_b=-10:10",
        "--samples",
        "32",
        "--T",
        "0.5",
        "--chunk-size",
        "2",
        "--quiet",
    ]
    killed = tmp_path / "killed"
    done = kill_mid_run([*args, "--out", str(killed)], killed / "sweep" / "chunks")
    assert 3 <= done < 64, f"the kill must land mid-run ({done} of 64 chunks)"
    assert not (killed / "indices.json").exists()

    def cli(*extra: str) -> subprocess.CompletedProcess:
        argv = [sys.executable, "-m", "jaxchair", *args, *extra]
        return subprocess.run(argv, capture_output=True, text=True, timeout=300, env=env_with())

    resumed = cli("--out", str(killed), "--resume")
    assert resumed.returncode == 0, resumed.stderr
    full = cli("--out", str(tmp_path / "full"))
    assert full.returncode == 0, full.stderr
    indices = [json.loads((d / "indices.json").read_text()) for d in (killed, tmp_path / "full")]
    assert indices[0] == indices[1]
