"""`jaxchair plot`: redraw a sweep's maps from its saved dataset, without recomputing."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from jaxchair.cli import _app, _options
from jaxchair.cli._app import UsageError
from jaxchair.cli.sweep import check_map_axes


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "plot",
        help="redraw a sweep's maps from its saved dataset (no recompute)",
        description="Redraw the stability and power maps of a finished sweep from its "
        "sweep.nc, e.g. over other axes (--x, --y), and print its summary.",
    )
    p.add_argument("folder", type=Path, help="a sweep output folder (or its sweep.nc)")
    p.add_argument(
        "--out",
        type=Path,
        metavar="FOLDER",
        help="where to write the pictures (default the folder)",
    )
    _options.add_map_axes(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from jaxchair.plotting import sweep_summary_lines, write_sweep_figures

    ds, spec = load_sweep(args.folder)
    check_map_axes(args, spec)
    out = args.out or (args.folder if args.folder.is_dir() else args.folder.parent)
    _app.check_writable(out, "--out", folder=True)

    def finish(paths: list[Path]) -> None:
        for line in sweep_summary_lines(ds):
            print(line)
        print(f"wrote {', '.join(p.name for p in paths)} in {out}/")

    return _app.run_stage(lambda: write_sweep_figures(ds, out, args.x, args.y), finish)


def load_sweep(path: Path) -> tuple[Any, Any]:
    """A sweep dataset and its spec, or one `UsageError` line saying why it is not one."""
    from jaxchair.sim._metrics import METRIC_NAMES
    from jaxchair.studies.sweep import load_dataset, spec_of

    try:
        ds = load_dataset(path)
    except ValueError:
        raise
    except Exception as exc:  # noqa: BLE001 - netCDF4/HDF5/xarray raise many kinds
        raise UsageError(
            f"{str(path)!r} is not a readable NetCDF file: {_app.one_line(exc)}"
        ) from None
    if ds.attrs.get("title") != "jaxchair sweep" or "spec" not in ds.attrs:
        raise UsageError(f"{str(path)!r} is not a jaxchair sweep dataset (no sweep spec in it)")
    try:
        spec = spec_of(ds)
    except (ValueError, RecursionError) as exc:
        raise UsageError(f"{str(path)!r}: its stored sweep spec is invalid: {exc}") from None
    missing = [m for m in METRIC_NAMES if m not in ds.data_vars]
    missing += [a for a in (*spec.axes, "controller") if a not in ds.coords]
    if missing:
        raise UsageError(f"{str(path)!r} lacks {', '.join(missing[:4])}: not a complete sweep")
    return ds, spec
