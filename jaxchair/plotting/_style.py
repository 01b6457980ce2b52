"""What every figure shares: new figures (pyplot's or bare), whole-file saving, the
controllers' titles and the axis labels a dataset carries.

Nothing here imports matplotlib at module level: `import jaxchair` stays free of it, and
only a figure drawn for a person to see loads pyplot.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from jaxchair.io import atomic_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

CONTROLLER_TITLES = {
    "hsmc": "CM + HSMC",
    "qsmc": "PM + QSMC",
    "lqr_cm": "CM + LQR",
    "lqr_pm": "PM + LQR",
    "lqi_cm": "CM + LQI",
    "lqi_pm": "PM + LQI",
}


def new_figure(figsize: tuple[float, float], shown: bool = True) -> Figure:
    """An empty figure of `figsize` inches (add panels with `fig.subplots`).

    Arguments:
    - `figsize`: (width, height) in inches.
    - `shown`: a pyplot figure, which a notebook displays inline and `plt.close` ends (what
      the `plot_*` functions return); else a bare `Figure` that touches no global state,
      for pictures that only go to files.

    `plt.subplots(..., figsize=s)` is `plt.figure(figsize=s).subplots(...)`, so either way
    the panels and the pixels are those `plt.subplots` draws.
    """
    if shown:
        # pyplot only here: it holds global state, and with matplotlib it costs ~1 s to import.
        import matplotlib.pyplot as plt

        return plt.figure(figsize=figsize)
    from matplotlib.figure import Figure  # matplotlib itself only when drawing, too

    return Figure(figsize=figsize)


def save_figure(fig: Any, path: str | Path, dpi: float = 120) -> None:
    """`fig.savefig(path)`, written whole (`atomic_path`): never a half-written picture, and
    never through a link to a file elsewhere. The format is `path`'s suffix (PNG if none).

    Arguments:
    - `fig`: the figure; `path`: the file; `dpi`: its resolution.
    """
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=fmt)


def write_files(out: Path, files: dict[str, bytes]) -> list[Path]:
    """Write each `name -> content` of `files` into the folder `out` (created if needed),
    each whole (`atomic_path`: never half-written, never through a link); the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, content in files.items():
        with atomic_path(out / name) as tmp:
            tmp.write_bytes(content)
        paths.append(out / name)
    return paths


def axis_label(ds: Any, name: str) -> str:
    """ "long name (units)" of the input `name`, from its attributes in `ds`."""
    attrs = ds[name].attrs
    return f"{attrs.get('long_name', name)} ({attrs.get('units', '')})"


def map_axes(ds: Any, x: str | None, y: str | None) -> tuple[str, str | None]:
    """The inputs a map of `ds` draws (`default_map_axes` over its swept inputs)."""
    dims = [d for d in ds["balanced"].dims if d != "controller"]
    if dims == ["sample"]:
        names = [c for c in ds.coords if ds[c].dims == ("sample",) and c != "sample"]
    else:
        names = dims
    return default_map_axes(names, x, y)


def default_map_axes(axes: Sequence[str], x: str | None, y: str | None) -> tuple[str, str | None]:
    """The inputs a map draws: `x` and `y` where given, else the first two swept axes."""
    x = x or axes[0]
    y = y if y is not None else (axes[1] if len(axes) > 1 else None)
    return x, y
