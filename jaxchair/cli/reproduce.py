"""`jaxchair reproduce`: the paper's Section 5 (Cases 1 and 2), its figures and claims."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from jaxchair.cli import _app, _options
from jaxchair.cli._app import UsageError
from jaxchair.cli._types import Grammar

DEFAULT_REPRODUCE_DIR = Path("jaxchair-results") / "reproduce"


def add_parser(sub: Any) -> None:
    from jaxchair.studies.variants import VARIANTS

    p = sub.add_parser(
        "reproduce",
        help="re-run the paper's Section 5: figures, summary.json, report.md",
        description="Re-run the paper's Cases 1 and 2 (CM+HSMC vs PM+QSMC) and check its claims.",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="FOLDER",
        help=f"output folder (default {DEFAULT_REPRODUCE_DIR}, with --variant NAME "
        f"{DEFAULT_REPRODUCE_DIR}-NAME)",
    )
    p.add_argument(
        "--variant",
        choices=list(VARIANTS),
        help="re-run on a less ideal chair: "
        + "; ".join(f"{v.name}: {v.description}" for v in VARIANTS.values()),
    )
    p.add_argument(
        "--case", choices=["1", "2", "all"], default="all", help="which case (default all)"
    )
    _options.add_config_options(p, ("T", "dt"))
    _options.add_gains_options(p, Grammar.VALUE, gain=False)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from jaxchair.sim import SimConfig
    from jaxchair.studies.reproduce import PAIRS, get_variant, reproduce, variant_options

    config = SimConfig(**_options.config_values(args))  # validate before any compute
    if args.variant is not None:  # its control period must divide T too
        variant_options(get_variant(args.variant), config.T, config.dt)
    gains = _options.load_gains_files(args.gains)
    paired = [c for _, c in PAIRS]
    for name in gains:
        if name not in paired:
            raise UsageError(
                f"--gains: the file for {name!r} does not apply: reproduce runs {' and '.join(paired)}"
            )
    cases = (1, 2) if args.case == "all" else (int(args.case),)
    out = args.out
    if out is None:  # a variant never writes into the paper's reproduction
        out = DEFAULT_REPRODUCE_DIR
        if args.variant is not None:
            out = out.with_name(f"{out.name}-{args.variant}")
    _app.check_writable(out, "--out", folder=True)
    log = _app.timed_log()
    return _app.run_stage(
        lambda: reproduce(
            out, cases=cases, T=config.T, dt=config.dt, gains=gains, log=log, variant=args.variant
        ),
        lambda _: print(f"wrote {out / 'report.md'}, {out / 'summary.json'} and figures in {out}/"),
        partial=f"what was written is in {out}/",
    )
