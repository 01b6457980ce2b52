"""`jaxchair boundary`: where `balanced` (or `tracking`) changes along one axis, by
bisection per line."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from jaxchair.cli import _app, _options
from jaxchair.cli._app import UsageError
from jaxchair.cli._types import finite_float
from jaxchair.cli.sweep import add_spec_options, build_sweep_spec
from jaxchair.plotting import plot_boundary_map

DEFAULT_BOUNDARY_DIR = Path("jaxchair-results") / "boundary"


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "boundary",
        help="the balanced region's boundary by bisection along lines (far fewer runs than a grid)",
        description="Find where `balanced` changes along one axis (--search) for every line "
        "of the other grid axes: a coarse scan (the search axis's START:STOP:COUNT) brackets "
        "each change, bisection narrows it to --tol. Takes the sweep flags.",
    )
    add_spec_options(p)
    p.add_argument(
        "--search", required=True, metavar="AXIS", help="the axis to bisect along, e.g. delta_m_b"
    )
    p.add_argument(
        "--tol", type=finite_float, required=True, metavar="VALUE", help="bisection tolerance"
    )
    _options.add_verdict(p)
    _options.add_folder_options(p, DEFAULT_BOUNDARY_DIR)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from jaxchair.runtime import use_cpu_cores
    from jaxchair.studies.boundary import check_boundary, check_boundary_folder

    spec = build_sweep_spec(args)
    if args.search not in spec.axes:
        raise UsageError(
            f"--search {args.search!r} is not a swept axis; axes: {', '.join(spec.axes)}"
        )
    check_boundary(spec, args.search, args.tol)  # before any compute, as every input
    # Its two files are recomputed whole: a folder holding them is rewritten with
    # --overwrite; one holding anything else, or in use by another run, is refused.
    _app.check_writable(args.out, "--out", folder=True)
    if check_boundary_folder(args.out) and not args.overwrite:
        raise UsageError(
            f"--out {str(args.out)!r} already holds a boundary; use --overwrite to replace it"
        )
    use_cpu_cores(args.host_devices)
    return _app.run_stage(lambda: _compute(args, spec), lambda _: None)


def _compute(args: argparse.Namespace, spec: Any) -> Any:
    from jaxchair.io import save_dataset
    from jaxchair.studies.boundary import BOUNDARY_FILE, MAP_FILE, boundary_folder, find_boundary

    start = time.perf_counter()
    with boundary_folder(args.out):
        ds = find_boundary(
            spec, search=args.search, tol=args.tol, verdict=args.verdict, progress=not args.quiet
        )
        save_dataset(ds, args.out / BOUNDARY_FILE)
        lines = [d for d in spec.axes if d != args.search]
        if len(lines) == 1:
            plot_boundary_map(ds, path=args.out / MAP_FILE)
        else:  # an earlier run's map would sit beside this boundary
            (args.out / MAP_FILE).unlink(missing_ok=True)
    used, grid = ds.attrs["n_simulations"], ds.attrs["grid_equivalent_simulations"]
    print(
        f"{used} simulations instead of {grid} for a grid of spacing {args.tol:g} "
        f"({grid / used:.1f}x fewer); wrote {args.out / BOUNDARY_FILE} "
        f"({time.perf_counter() - start:.1f} s)"
    )
    return ds
