"""`import jaxchair` is cheap: neither it nor `import jaxchair.cli` loads
`matplotlib.pyplot`, which holds process-wide state and, with matplotlib, costs about a
second to import. Only a figure drawn for a person to see loads it.

Checked in a fresh interpreter (one, to keep the quick loop quick), since this test process
may have loaded pyplot already.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import jaxchair

ROOT = Path(jaxchair.__file__).resolve().parents[1]

PROBE = """
import json, sys
loaded = {}
import jaxchair
loaded["jaxchair"] = sorted(m for m in ("matplotlib", "matplotlib.pyplot") if m in sys.modules)
import jaxchair.plotting, jaxchair.cli
loaded["jaxchair.cli"] = sorted(m for m in ("matplotlib.pyplot",) if m in sys.modules)
print(json.dumps(loaded))
"""


def test_import_jaxchair_loads_no_pyplot():
    # `-c` puts the working directory first on the path: this checkout's jaxchair.
    done = subprocess.run(
        [sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, check=True
    )
    loaded = json.loads(done.stdout.strip().splitlines()[-1])
    assert "matplotlib.pyplot" not in loaded["jaxchair"], loaded
    assert loaded["jaxchair.cli"] == [], loaded


DRAW = """
import sys
import numpy as np
import jaxchair as jc
from jaxchair.plotting import render_sweep_figures
from jaxchair.sim._metrics import METRIC_FLAG_MEANINGS, METRIC_NAMES
from jaxchair.studies.sweep import sample_points, to_dataset

spec = jc.SweepSpec(controllers=("qsmc",), grid=(jc.GridAxis("theta_b0", -0.2, 0.2, 3),
                    jc.GridAxis("delta_m_b", -10.0, 10.0, 2)), config=jc.SimConfig(T=0.05))
n = spec.n_points
metrics = {k: np.linspace(0.0, 1.0, n) for k in METRIC_NAMES if k not in METRIC_FLAG_MEANINGS}
metrics.update({k: np.arange(n) % 2 == 0 for k in METRIC_FLAG_MEANINGS})
files = render_sweep_figures(to_dataset(spec, sample_points(spec), {"qsmc": metrics}, {}))
print(sorted(files), "matplotlib.pyplot" in sys.modules)
"""


@pytest.mark.slow
def test_pictures_for_files_load_no_pyplot():
    # `jaxchair sweep` and `jaxchair plot` draw into files only: bare Figures, no pyplot.
    done = subprocess.run(
        [sys.executable, "-c", DRAW], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert done.stdout.strip().endswith("False"), done.stdout
