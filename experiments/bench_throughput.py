"""Throughput of jaxchair's sweep engine against a NumPy baseline and a scipy loop (issue 5).

    python experiments/bench_throughput.py            # the full run (a few minutes, 2 cores)
    python experiments/bench_throughput.py --quick    # a smoke run (seconds)

The same code as `jaxchair bench`; this script writes experiments/results/bench.json by
default. Options: see `jaxchair bench --help`.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run from a checkout without installing

from jaxchair.cli import main  # noqa: E402

if __name__ == "__main__":
    argv = sys.argv[1:]
    if "--out" not in argv:
        argv += ["--out", str(HERE / "results" / "bench.json")]
    raise SystemExit(main(["bench", *argv]))
