"""The prepared GPU check runs (here on the CPU, in its quick form) and reports every row."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "gpu_check.py"


def test_gpu_check_quick_run_reports_throughput_and_time_to_map(tmp_path, cheap_child_compiles):
    out = tmp_path / "gpu_check.json"
    subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--out", str(out)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    report = json.loads(out.read_text(encoding="utf-8"))
    assert report["device"].startswith("cpu")
    rows = report["throughput"]
    assert {r["precision"] for r in rows} == {"float64", "float32"}
    assert all(r["scenario_steps_per_s"] > 0 for r in rows)
    # On a CPU the cache-sized scan blocks apply; on a GPU they must not (None there).
    assert all(r["scan_block"] == 512 for r in rows)
    maps = report["time_to_map"]
    assert [(r["controller"], r["stop_at"]) for r in maps] == [
        ("hsmc", "horizon"),
        ("hsmc", "fall"),
        ("qsmc", "horizon"),
        ("qsmc", "fall"),
    ]
    assert all(0 < r["steps_fraction"] <= 1.5 for r in maps)
