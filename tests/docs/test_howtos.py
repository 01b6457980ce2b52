"""The how-tos' code runs: each page's ```python blocks, in order, in a fresh interpreter.

A fresh process per page, since the pages register models and controllers by name and
enable float64, which would leak into the tests beside them. The pages keep their sizes
small (a few seconds of simulated time, tens of scenarios) so that this stays a test.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HOWTOS = sorted((ROOT / "docs" / "how-to").glob("*.md"))
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
NAMES = re.compile(r"\bjaxchair(?:\.\w+)+")


def code_of(page: Path) -> str:
    return "\n".join(BLOCK.findall(page.read_text()))


def test_every_howto_page_is_found():
    names = {p.name for p in HOWTOS}
    assert {"add-a-model.md", "add-a-controller.md", "add-a-metric.md", "add-a-study.md"} <= names


@pytest.mark.slow
@pytest.mark.parametrize("page", [p for p in HOWTOS if code_of(p)], ids=lambda p: p.stem)
def test_howto_code_runs(page, tmp_path, cheap_child_compiles):
    code = code_of(page)
    private = [path for path in NAMES.findall(code) if "._" in path]
    assert not private, f"{page.name} uses private names {private}: a how-to uses public ones"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, f"{page.name}:\n{done.stderr[-3000:]}"
