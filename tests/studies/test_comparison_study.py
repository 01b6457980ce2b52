"""experiments/comparison_study.py end to end, in its --quick mode (tiny grid, T = 4 s)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

import jaxchair as jc

# Every test here compiles whole studies or runs subprocesses: `-m "not slow"` skips them.
pytestmark = [pytest.mark.slow, pytest.mark.cli]

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "comparison_study.py"


def _study():
    spec = importlib.util.spec_from_file_location("comparison_study", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_quick_study_writes_table_maps_and_settings(tmp_path):
    study = _study()
    gains_dir = tmp_path / "gains"
    gains_dir.mkdir()
    # A tuned-gains file for lqr_cm only (the path is what is tested, not these weights);
    # hsmc has none and must be reported as not tuned.
    tuned = jc.LQRConventionalGains(q_theta_b=20.0, r_w=2e-4)
    jc.save_gains(gains_dir / "lqr_cm_tuned_gains.json", jc.lqr_cm(), tuned)
    out = tmp_path / "out"
    argv = ["--quick", "--out", str(out), "--gains-dir", str(gains_dir)]
    argv += ["--controllers", "hsmc,lqr_cm", "--conditions", "ideal,all"]
    assert study.main(argv) == 0

    files = ["table.md", "table.json", "study.json", "maps.png", "maps_ideal.png", "maps_all.png"]
    for name in files:
        assert (out / name).stat().st_size > 0, name

    table = json.loads((out / "table.json").read_text())
    assert list(table["columns"]) == list(study.COLUMNS)
    keys = [(r["condition"], r["controller"], r["gains"]) for r in table["rows"]]
    assert keys == [
        (condition, controller, gains)
        for condition in ("ideal", "all")
        for controller, sets in (("hsmc", ("paper", "tuned")), ("lqr_cm", ("default", "tuned")))
        for gains in sets
    ]
    rows = {k: r for k, r in zip(keys, table["rows"], strict=True)}
    for condition in ("ideal", "all"):
        assert rows[(condition, "hsmc", "tuned")]["status"] == "not tuned"
    ran = [r for r in table["rows"] if r["status"] == "ok"]
    assert len(ran) == 6
    for r in ran:
        assert set(study.COLUMNS) <= set(r), r
        assert r["n"] == 9
        assert 0 <= r["balanced_within_limits"] <= r["balanced"] <= 1 - r["fell"]
        assert 0 <= r["tracking"] <= r["balanced"]
        assert r["pendulum_overrun"] is None  # conventional chairs have no pendulum
        if r["condition"] == "all":
            # real saturation: applied torque never exceeds the limits
            assert r["balanced_within_limits"] == r["balanced"]
            if r["balanced"] > 0:
                assert r["median_peak_abs_tau_w"] <= study.LIMITS["tau_w_max"]
                assert 0 <= r["saturated_fraction"] <= 1
        else:
            assert r["saturated_fraction"] is None
    # something balances within 4 s, so the medians are numbers, not placeholders
    assert any(r["balanced"] > 0 and r["median_energy"] > 0 for r in ran)

    md = (out / "table.md").read_text()
    assert "| " + " | ".join(study.COLUMNS.values()) + " |" in md
    assert md.count("| hsmc | tuned | ideal | not tuned |") == 1
    assert len([line for line in md.splitlines() if line.startswith("| lqr_cm |")]) == 2 + 4

    settings = json.loads((out / "study.json").read_text())
    assert settings["settings"]["gains"]["lqr_cm"]["tuned"] == jc.io.gains_to_dict(tuned)
    assert settings["settings"]["gains"]["hsmc"]["tuned"] is None
    assert settings["settings"]["grid"]["theta_b0"]["count"] == 3
    assert settings["settings"]["conditions"]["all"]["delay_periods"] == 1
    assert settings["timings"]["wall_seconds"] > 0
    assert settings["versions"]["jax"]
