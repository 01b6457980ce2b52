"""`experiments/world_study.py` runs from one command (a smoke run of one controller)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.cli]

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "world_study.py"


def test_world_study_quick_run_writes_its_tables_and_figures(tmp_path, cheap_child_compiles):
    out = tmp_path / "world"
    subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--controllers", "hsmc", "--out", str(out)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    study = json.loads((out / "study.json").read_text(encoding="utf-8"))
    for part in ("ramp", "push", "lean"):
        assert set(study[part]["hsmc"]["paper"]) == {"ideal", "saturated"}
    ramp = study["ramp"]["hsmc"]["paper"]["ideal"]
    assert len(ramp["slopes"]) == 5 and len(ramp["masses"]) == 3
    assert 0.0 <= ramp["holds_fraction"] <= ramp["balanced_fraction"] <= 1.0
    for name in ("tables.md", "ramp_maps.png", "lean.png"):
        assert (out / name).stat().st_size > 0
    # --redraw rebuilds the outputs from study.json alone, computing nothing.
    (out / "tables.md").unlink()
    subprocess.run(
        [sys.executable, str(SCRIPT), "--redraw", "--out", str(out)], check=True, timeout=120
    )
    assert "Ramp map" in (out / "tables.md").read_text(encoding="utf-8")
