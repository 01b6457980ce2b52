"""`jaxchair bench`: the sweep engine's throughput against NumPy, numba, diffrax and scipy."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from jaxchair.cli import _app, _options


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "bench",
        help="throughput of the sweep engine vs NumPy, numba, diffrax and scipy (table + JSON)",
        description="Time jaxchair's sweep engine (PM + QSMC, metrics-only) against a vectorized "
        "NumPy implementation, a hand-written numba kernel on all cores, diffrax (vmapped, "
        "classical RK4) and a per-scenario scipy solve_ivp loop, after checking all agree "
        "(numba and diffrax: pip install jaxchair[bench], else skipped); "
        "then sweep the 121 x 71 stability grid in float64 and float32, compile again from the "
        "persistent cache, and run a 10^6-scenario sweep in a fresh process, and judge every "
        "target (about 3 minutes on 2 cores).",
    )
    p.add_argument("--quick", action="store_true", help="tiny batches and horizons (smoke run)")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("jaxchair-results") / "bench.json",
        metavar="FILE.json",
        help="JSON file (default jaxchair-results/bench.json)",
    )
    _options.add_host_devices(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from jaxchair.runtime import use_cpu_cores

    use_cpu_cores(args.host_devices)
    _app.check_writable(args.out, "--out")

    def compute():
        from jaxchair.bench import run_bench

        return run_bench(quick=args.quick, log=lambda msg: print(msg, file=sys.stderr, flush=True))

    def finish(result) -> None:
        from jaxchair.bench import format_table
        from jaxchair.io import atomic_write_text

        atomic_write_text(args.out, json.dumps(result, indent=2, allow_nan=False) + "\n")
        print(format_table(result))
        print(f"\nwrote {args.out}")

    return _app.run_stage(compute, finish)
