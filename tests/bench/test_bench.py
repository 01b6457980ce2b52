"""The benchmark harness: the NumPy baseline gives the library's numbers, and the agreement
check refuses an implementation that does not."""

from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxchair as jc
from jaxchair.bench import format_table, run_bench
from jaxchair.bench._checks import WRONG, compare_metrics
from jaxchair.bench._numpy import pendulum_terms_numpy, simulate_numpy, solve_ivp_integrator
from jaxchair.bench._peers import PEERS
from jaxchair.bench._scenarios import CONTROLLER
from jaxchair.bench._table import target_evidence
from jaxchair.bench._targets import judge_target
from jaxchair.bench._timing import _EngineRunner, paired_ratio, repeat_spread

from ..helpers import random_states
from . import _library

# The tests that run or compile the benchmark's implementations are `slow`; the verdict
# logic, the model terms and the grid spec run in the quick loop.

CONFIG = jc.SimConfig(T=0.3)
# The third scenario falls (at t = 0.248 s); the fourth is Case 1's inputs.
THETA_B0 = np.array([0.2, -0.25, 1.3, 0.2])
DELTA_M_B = np.array([-20.0, 10.0, 20.0, 0.0])
OMEGA_D = np.array([10.0, 10.0, 10.0, 20.0])


def library_metrics(controller: str, dtype=jnp.float64) -> dict[str, np.ndarray]:
    return _library.library_metrics(controller, (THETA_B0, DELTA_M_B, OMEGA_D), CONFIG, dtype)


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    return library_metrics("qsmc")


@pytest.mark.slow
def test_numpy_baseline_gives_the_library_metrics(reference):
    got = simulate_numpy(THETA_B0, DELTA_M_B, OMEGA_D, config=CONFIG)
    assert set(got) == set(jc.sim.METRIC_NAMES)
    assert reference["fell"].tolist() == [False, False, True, False]
    np.testing.assert_allclose(reference["t_fall"][2], 0.248, atol=1e-9)
    for name in jc.sim.METRIC_NAMES:
        if reference[name].dtype == np.bool_:
            np.testing.assert_array_equal(got[name], reference[name], err_msg=name)
        else:
            np.testing.assert_allclose(
                got[name], reference[name], rtol=1e-10, atol=1e-12, equal_nan=True, err_msg=name
            )
    assert compare_metrics(got, reference, rtol=1e-9)["ok"]


@pytest.mark.slow
def test_numpy_hsmc_gives_the_library_metrics():
    ref = library_metrics("hsmc")
    got = simulate_numpy(THETA_B0, DELTA_M_B, OMEGA_D, controller="hsmc", config=CONFIG)
    report = compare_metrics(got, ref, rtol=1e-9)
    assert report["ok"], report["failures"]


@pytest.mark.slow
def test_numpy_baseline_keeps_float32(reference):
    got = simulate_numpy(THETA_B0.astype(np.float32), DELTA_M_B, OMEGA_D, config=CONFIG)
    for name, value in got.items():
        assert value.dtype in (np.bool_, np.float32), (name, value.dtype)
    report = compare_metrics(got, reference, rtol=1e-3)
    assert report["ok"], report["failures"]
    assert report["worst_scaled_error"] > 1e-9  # it really ran in float32


def test_numpy_terms_are_appendix_a():
    rng = np.random.default_rng(0)
    q, dq = random_states(rng, 3, 16)
    params = {"b": 0.1, "J_b": 0.3, "m_b": 60.0}
    nominal = jc.TABLE_2.replace(**params)
    full = {k: float(getattr(nominal, k)) for k in jc.physics.PARAM_NAMES}
    mass, h, g = pendulum_terms_numpy(q, dq, full)
    want = jax.vmap(lambda a, b: jc.physics.pendulum_terms(a, b, nominal))(
        jnp.asarray(q), jnp.asarray(dq)
    )
    for x, y in zip((mass, h, g), want, strict=True):
        np.testing.assert_allclose(x, np.asarray(y), rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_scipy_loop_agrees_with_rk4(reference):
    config = jc.SimConfig(T=0.02)
    rk4 = simulate_numpy(THETA_B0[:2], DELTA_M_B[:2], OMEGA_D[:2], config=config)
    ivp = simulate_numpy(
        THETA_B0[:2],
        DELTA_M_B[:2],
        OMEGA_D[:2],
        config=config,
        integrator=solve_ivp_integrator(1e-10, 1e-10),
    )
    report = compare_metrics(ivp, rk4, rtol=1e-6, names=("max_abs_theta_b", "peak_abs_tau_w"))
    assert report["ok"], report["failures"]


@pytest.mark.slow
def test_agreement_check_catches_a_wrong_implementation(reference):
    # 1% heavier pendulum in the plant only: a plausible slip in a hand-written baseline.
    wrong = simulate_numpy(THETA_B0, DELTA_M_B, OMEGA_D, config=CONFIG, plant={"m_p": 15.6})
    report = compare_metrics(wrong, reference, rtol=1e-9)
    assert not report["ok"] and report["failures"]
    assert report["worst_scaled_error"] > 1e-6
    json.dumps(report, allow_nan=False)
    # NaN pattern and booleans are compared too.
    nan_moved = dict(reference, t_fall=np.where(reference["fell"], np.nan, 1.0))
    assert not compare_metrics(nan_moved, reference, rtol=1.0)["ok"]
    flipped = dict(reference, fell=~reference["fell"])
    report = compare_metrics(flipped, reference, rtol=1.0)
    assert not report["ok"] and report["bool_mismatches"]["fell"] == 4


def _rows(result, impl):
    return [r for r in result["results"] if r["impl"] == impl]


@pytest.mark.slow
@pytest.mark.cli
def test_run_bench_quick_is_json_and_all_agree(capsys, tmp_path, cheap_compiles):
    """The quick bench, once, from the command line (which computes `run_bench(quick=True)`
    and writes it): the table printed, strict JSON written, and everything in it."""
    from jaxchair.cli import main

    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "scen-steps/s" in printed and WRONG not in printed
    text = out.read_text()
    result = json.loads(text)
    assert json.dumps(result, allow_nan=False)
    assert result["settings"]["controller"] == "qsmc"
    assert main(["bench", "--quick", "--out", str(tmp_path)]) == 2  # a folder, not a file
    assert {
        "schema",
        "settings",
        "machine",
        "checks",
        "results",
        "ratios",
        "flops",
        "memory",
        "targets",
        "total_s",
    } <= set(result)
    assert {"cpu_model", "cpu_count", "jax", "jaxlib", "numpy", "XLA_FLAGS"} <= set(
        result["machine"]
    )
    assert WRONG not in text
    assert all(c["ok"] for c in result["checks"].values())
    installed = [name for name, peer in PEERS.items() if peer.version() is not None]
    assert set(result["checks"]) == {
        "jaxchair/float64",
        "jaxchair/float32",
        "numpy/float64",
        "numpy/float32",
        "scipy/float64",
        *(f"{name}/float64" for name in installed),
    }
    assert result["checks"]["jaxchair/float64"]["reference_falls"] == 1
    for impl in ("jaxchair", "numpy", "scipy"):
        rows = _rows(result, impl)
        assert rows and all(r["status"] == "ok" and r["steps_per_s"] > 0 for r in rows), impl
    for r in _rows(result, "jaxchair"):
        assert r["vs_numpy"] > 0 and r["vs_scipy"] > 0 and r["compile_s"] > 0
    for name in PEERS:  # float64 only, timed in the engine's rounds, or skipped
        rows = _rows(result, name)
        if name in installed:
            assert [r["dtype"] for r in rows] == ["float64"] and rows[0]["status"] == "ok"
            engine = next(r for r in _rows(result, "jaxchair") if r["dtype"] == "float64")
            assert engine[f"vs_{name}"] > 0
            assert len(rows[0]["repeat_steps_per_s"]) == engine["repeats"]
        else:
            assert rows[0]["status"] == "skipped"
    assert result["flops"]["per_scenario_step"] > 100
    # Both dtypes' engine rows were timed in the same interleaved rounds.
    f64, f32 = (
        next(r for r in _rows(result, "jaxchair") if r["dtype"] == d and r["batch"] == 4)
        for d in ("float64", "float32")
    )
    assert len(f64["repeat_steps_per_s"]) == len(f32["repeat_steps_per_s"]) == f64["repeats"]
    paired = result["ratios"]["float32_vs_float64"]["paired"]
    assert paired["min"] <= paired["median"] <= paired["max"]
    assert result["targets"]["float32_vs_float64"]["paired"] == paired
    # The sweep-level targets were measured, not skipped.
    grid, memory = result["sweeps"]["grid"], result["sweeps"]["memory"]
    assert grid["scenarios"] == 11 * 7 * 2 and grid["balanced_float64"] > 0
    assert grid["agree_fraction"] == 1 - grid["differ"] / grid["scenarios"]
    assert memory["samples"] == 2000 and memory["peak_rss_mib"] > 50
    assert memory["cold_compile_s"] > 0 and memory["balanced"] > 0
    for name in ("first_compile_s", "float32_verdicts", "sweep_peak_rss_gib", "auto_verdicts"):
        assert result["targets"][name]["measured"] is not None, name
    # Time to the map: every mode of both controllers, early exit and auto verdict-equal
    # to the full horizon in float64; numba's row where it is installed.
    maps = result["sweeps"]["time_to_map"]["controllers"]
    for controller, rows in maps.items():
        modes = [(r["precision"], r["stop_at"]) for r in rows if r["impl"] == "jaxchair"]
        assert modes == [
            ("float64", "horizon"),
            ("float64", "fall"),
            ("float32", "fall"),
            ("auto", "fall"),
        ]
        for r in rows:
            if r["impl"] == "jaxchair" and r["precision"] != "float32":
                assert r["verdicts_differ"] == 0 and r["wall_s"] > 0, (controller, r)
        assert rows[-1]["impl"] == "numba"
    assert "time to the 11 x 7 map" in format_table(result)
    table = format_table(result)
    assert "jaxchair" in table and "numpy" in table and "scen-steps/s" in table
    assert "paired by round" in table and "stability grid 11 x 7" in table
    assert "vs numba" in table and "vs diffrax" in table
    assert "smoke run: judged at batch 4" in table


@pytest.mark.slow
def test_run_bench_refuses_to_time_a_wrong_implementation():
    result = run_bench(quick=True, implementations=("numpy",), numpy_plant={"m_p": 15.6})
    json.dumps(result, allow_nan=False)
    assert not result["checks"]["numpy/float64"]["ok"]
    rows = _rows(result, "numpy")
    assert rows and all(r["status"] == WRONG and r["steps_per_s"] is None for r in rows)
    assert WRONG in format_table(result)


def test_paired_ratio_cancels_a_slow_spell_that_the_ratio_of_medians_does_not():
    # Round by round `fast` is 2x `slow`; the machine halves in speed for the last 4 of 7
    # rounds, which puts the two medians in different spells.
    spell = [1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5]
    fast = {"repeat_steps_per_s": [2 * s for s in spell], "steps_per_s": None}
    slow = {"repeat_steps_per_s": [1 * s for s in spell]}
    assert paired_ratio(fast, slow) == {"median": 2.0, "min": 2.0, "max": 2.0}
    assert repeat_spread(slow) == pytest.approx(1.0)
    assert paired_ratio(fast, {"repeat_steps_per_s": [1.0]}) is None  # not the same rounds
    assert repeat_spread(None) is None


@pytest.mark.parametrize(
    ("measured", "paired", "spread", "met", "why"),
    [
        (1.8, None, {"a": 0.05}, True, None),
        (1.5, {"median": 1.75, "min": 1.6, "max": 1.9}, {"a": 0.3}, False, "round by round"),
        (1.5, {"median": 1.5, "min": 1.4, "max": 1.6}, {"a": 0.4}, False, "undecided"),
        (1.2, {"median": 1.2, "min": 1.2, "max": 1.2}, {"a": 0.02}, False, "42 % short"),
    ],
)
def test_target_verdict_and_why(measured, paired, spread, met, why):
    t = judge_target("float32_vs_float64", measured, 16384, paired=paired, spread=spread)
    assert t["met"] is met and t["threshold"] == 1.7 and "16384" in t["target"]
    whys = [line for line in target_evidence(t) if line.startswith("why:")]
    assert (whys == []) if why is None else (len(whys) == 1 and why in whys[0])


def test_compile_target_is_met_below_its_threshold():
    assert judge_target("first_compile_s", 1.2, 4)["met"] is True
    assert judge_target("first_compile_s", 6.0, 4)["met"] is False
    assert judge_target("first_compile_s", None, 4)["met"] is None


def test_bench_grid_is_the_stability_grid_spec():
    # The bench repeats experiments/stability_grid.toml (an installed package has no
    # experiments folder); the two must describe the same sweep.
    from pathlib import Path

    from jaxchair.bench._sweeps import grid_spec
    from jaxchair.studies.spec import load_spec_toml

    toml = load_spec_toml(Path(__file__).parents[2] / "experiments" / "stability_grid.toml")
    assert grid_spec((121, 71), 20.0, "float64") == toml


def _split_fusions(precision: str) -> int:
    """Fused loops XLA:CPU's parallel task assigner split into tasks, in the bench's engine
    (QSMC, 4 KiB blocks: the same fusion shapes as at batch 16384)."""
    text = _EngineRunner(0).engine(precision, 4096, 10).compile(CONTROLLER).as_text()
    return text.count("outer_dimension_partitions")


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_no_fusion_of_the_engine_is_split_into_parallel_tasks(precision):
    """XLA:CPU splits a fused loop it calls compute-bound (flops > bytes) into tasks for its
    intra-op pool, which costs more than it gains when every core already runs a device
    (BENCHMARKS.md)."""
    assert _split_fusions(precision) == 0


@pytest.mark.slow
@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="XLA:CPU splits nothing on one core")
def test_split_fusions_are_detected(monkeypatch):
    """The check above can fail: with every zero term kept, float32 loops are split."""
    import jaxchair._xla.products as models

    monkeypatch.setattr(models, "known_zero", lambda x: False)
    assert _split_fusions("float32") > 0
