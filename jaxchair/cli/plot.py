"""`jaxchair plot`: redraw a sweep's maps from its saved dataset, without recomputing.

Where it writes follows the folder rules of `sweep`, `tune` and `boundary`
(`jaxchair.io`): it replaces only files it can show are jaxchair's.

- **The sweep's own folder** (the default): the pictures and `summary.txt` there are the
  sweep's (its `run.json` says so), and are redrawn in place.
- **Any other folder** (`--out`): empty or new, or holding only what an earlier `plot` wrote
  there, as its record `plot.json` shows by each file's checksum. A file of the same name
  that the record does not account for (the user's own `summary.txt`, or one edited since),
  anything else in the folder, or a link, is refused in one line, before anything is drawn.
"""

from __future__ import annotations

import argparse
import hashlib
import os
from pathlib import Path
from typing import Any

# Through the module, where the folder tests stand in its pictures and its writer.
from jaxchair import plotting
from jaxchair.cli import _app, _options
from jaxchair.cli._app import UsageError
from jaxchair.cli.sweep import check_map_axes

PLOT_FORMAT = "jaxchair-plot"
_HINT = "move it away or choose another folder with --out"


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
        help="where to write the pictures (default the folder); another folder must be new, "
        "empty or an earlier plot's",
    )
    _options.add_map_axes(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    ds, spec = load_sweep(args.folder)
    check_map_axes(args, spec)
    source = args.folder if args.folder.is_dir() else args.folder.parent
    out = args.out or source
    _app.check_writable(out, "--out", folder=True)
    check_plot_folder(out, source)

    def finish(files: dict[str, bytes]) -> None:
        write_plot_folder(out, source, files)
        for line in plotting.sweep_summary_lines(ds):
            print(line)
        print(f"wrote {', '.join(files)} in {out}/")

    return _app.run_stage(
        lambda: quietly(plotting.render_sweep_figures, ds, args.x, args.y), finish
    )


def quietly(draw: Any, *args: Any) -> Any:
    """`draw(*args)` with matplotlib's and NumPy's warnings about the drawing dropped
    (layout hints, an empty contour, an all-NaN panel): they are about the picture, not
    the user's input, and printed they bury the summary in multi-line noise."""
    import warnings

    import numpy as np

    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        return draw(*args)


def _is_sweep_folder(out: Path, source: Path) -> bool:
    """Whether `out` is the folder of the sweep being plotted: its run file is a sweep's."""
    from jaxchair.io import FolderError, read_run_file
    from jaxchair.studies.sweep import RUN_FILE, SWEEP_FORMAT

    try:
        if not os.path.samefile(out, source) or not (out / RUN_FILE).is_file():
            return False
        read_run_file(out / RUN_FILE, SWEEP_FORMAT, ("spec", "chunk_size"), _HINT)
    except (OSError, FolderError):  # not a sweep's: the rules of any other folder apply
        return False
    return True


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _record(out: Path) -> dict[str, list[str]]:
    """The checksums `plot.json` in `out` lists per file ({} without one)."""
    from jaxchair.io import damaged, read_run_file
    from jaxchair.studies.sweep import PLOT_RECORD

    path = out / PLOT_RECORD
    if not path.exists():
        return {}
    doc = read_run_file(path, PLOT_FORMAT, ("files",), _HINT)
    files = doc["files"]
    if not isinstance(files, dict) or not all(
        isinstance(v, list) and all(isinstance(h, str) for h in v) for v in files.values()
    ):
        raise damaged(path, "its files are not lists of checksums", _HINT)
    return files


def check_plot_folder(out: Path, source: Path, locked: bool = False) -> None:
    """Refuse (`FolderError`, one line naming the entry) a folder `plot` may not write.

    Arguments:
    - `out`: where the pictures go (it may not exist).
    - `source`: the folder of the dataset plotted.
    - `locked`: whether this process holds `out`'s lock (else a holder is refused).

    The rules are the module's. Reads only.
    """
    from jaxchair.io import FolderError, check_folder, probe_lock
    from jaxchair.studies.sweep import PLOT_RECORD, plot_inventory

    if not out.exists() and not out.is_symlink():
        return
    if not out.is_dir():
        raise FolderError(f"output {str(out)!r} exists and is not a folder")
    if not locked:
        probe_lock(out)  # a sweep (or another plot) writing there now
    for name in (*plotting.SWEEP_FIGURE_FILES, PLOT_RECORD):
        target = out / name
        if target.is_symlink() or (target.exists() and not target.is_file()):
            what = "a link" if target.is_symlink() else "not a regular file"
            raise FolderError(
                f"{str(target)!r} is {what}, not a file jaxchair plot wrote (it never writes "
                f"through links); {_HINT}"
            )
    if _is_sweep_folder(out, source):
        return
    try:
        contents = check_folder(out, plot_inventory())
    except FolderError as exc:
        raise FolderError(
            f"{exc} (jaxchair plot writes only into a new or empty folder, or an earlier plot's)"
        ) from None
    if contents is None:
        return
    record = _record(out)
    changed, foreign = [], []
    for path in contents.results:
        name = path.name
        if name in plotting.SWEEP_FIGURE_FILES and _sha256(path) not in record.get(name, []):
            (changed if name in record else foreign).append(name)
    for names, what in (
        (foreign, "files jaxchair plot did not write"),
        (changed, "files changed since jaxchair plot wrote them"),
    ):
        if names:
            more = f" and {len(names) - 2} more" if len(names) > 2 else ""
            listed = ", ".join(map(repr, names[:2])) + more
            raise FolderError(f"output folder {str(out)!r} holds {what} ({listed}); {_HINT}")


def write_plot_folder(out: Path, source: Path, files: dict[str, bytes]) -> None:
    """Write `files` into `out` under its lock, checked again there (`check_plot_folder`).

    Outside the sweep's own folder, `plot.json` first lists each file's checksum before and
    after, then after only: a run killed in between leaves every file one its record
    accounts for, so the next `plot` there is not refused.
    """
    from jaxchair.io import FolderLock, run_file_body, write_json
    from jaxchair.studies.sweep import PLOT_RECORD

    with FolderLock(out, "jaxchair plot"):
        check_plot_folder(out, source, locked=True)
        if _is_sweep_folder(out, source):
            plotting.write_files(out, files)
            return
        new = {name: hashlib.sha256(content).hexdigest() for name, content in files.items()}
        old = {name: _sha256(out / name) for name in files if (out / name).is_file()}
        body = {"dataset": str(source.resolve())}

        def record(names: dict[str, list[str]]) -> None:
            write_json(out / PLOT_RECORD, run_file_body(PLOT_FORMAT, {**body, "files": names}))

        record({n: sorted({new[n], old.get(n, new[n])}) for n in files})
        plotting.write_files(out, files)
        record({n: [new[n]] for n in files})


PLOTTED_VARIABLES = (
    "fell",
    "diverged",
    "balanced",
    "pendulum_overrun",
    "energy_w",
    "peak_abs_power_w",
    "max_abs_theta_p",
)
"""The metrics `plot` draws and summarises: a dataset without one cannot be plotted. A
newer verdict (`tracking`) is drawn where present, so a dataset written before it is
plotted as it was."""


def load_sweep(path: Path) -> tuple[Any, Any]:
    """A sweep dataset and its spec, or one `UsageError` line saying why it is not one.

    Besides the sweep's title, spec, axes and `PLOTTED_VARIABLES`, every verdict present
    (`balanced`, `fell`, ...) must be boolean and every other metric numeric: a `balanced`
    of floats is not a sweep's, and drawing it would fail with NumPy's message.
    """
    from jaxchair.sim import METRIC_FLAG_MEANINGS, METRIC_NAMES
    from jaxchair.studies.sweep import load_dataset, spec_of

    try:
        ds = quietly(load_dataset, path)  # xarray's decoding hints are not for the user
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
    missing = [m for m in PLOTTED_VARIABLES if m not in ds.data_vars]
    missing += [a for a in (*spec.axes, "controller") if a not in ds.coords]
    if missing:
        raise UsageError(f"{str(path)!r} lacks {', '.join(missing[:4])}: not a complete sweep")
    for name in METRIC_NAMES:
        if name not in ds.data_vars:
            continue
        kind = ds[name].dtype.kind
        wanted = "b" if name in METRIC_FLAG_MEANINGS else "fiu"
        if kind not in wanted:
            what = "a boolean verdict" if wanted == "b" else "numbers"
            raise UsageError(
                f"{str(path)!r} is not a sweep dataset: its {name!r} is {ds[name].dtype}, "
                f"not {what}"
            )
    return ds, spec
