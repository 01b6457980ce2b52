"""Record the golden outputs: `python tests/golden/record.py [--python PYTHON]`.

Runs every case of `cases.py` with PYTHON's jaxchair (default this interpreter) and writes
`goldens.npz` (the arrays, no pickles) and `goldens.json` (the commit, machine and names).
Re-record only for a change that must move numbers, and say why in that commit.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from cases import machine, produce  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--python", default=sys.executable, help="interpreter with jaxchair")
    parser.add_argument("--commit", help="the commit PYTHON's jaxchair was installed from")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        arrays = produce(args.python, Path(tmp))
    source = subprocess.run(
        [args.python, "-c", "import jaxchair, os; print(os.path.dirname(jaxchair.__file__))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    commit = (
        args.commit
        or subprocess.run(
            ["git", "-C", source, "rev-parse", "HEAD"], capture_output=True, text=True
        ).stdout.strip()
    )
    np.savez(HERE / "goldens.npz", **arrays)
    meta = {"commit": commit or "unknown", "machine": machine(), "names": sorted(arrays)}
    (HERE / "goldens.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"recorded {len(arrays)} arrays at {meta['commit'][:12]} on {meta['machine']}")


if __name__ == "__main__":
    main()
