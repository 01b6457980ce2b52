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
