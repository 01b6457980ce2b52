"""A sweep's maps: outcome (stability) and metric maps over two inputs, its summary lines,
and the files `jaxchair sweep` and `jaxchair plot` write from them."""

from __future__ import annotations

import io
import json
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from jaxchair.plotting._outcomes import (
    OUTCOME_COLORS,
    OUTCOMES,
    TRACKING_COLORS,
    TRACKING_OUTCOMES,
    has_tracking,
    outcome_codes,
)
from jaxchair.plotting._style import (
    CONTROLLER_TITLES,
    axis_label,
    map_axes,
    new_figure,
    save_figure,
    write_files,
)
from jaxchair.sim import PAPER_CASES

METRIC_LABELS = {
    "peak_abs_power_w": "peak |P_w| (W)",
    "energy_w": "∫|P_w| dt (J)",
    "max_abs_theta_p": "max |θ_p| (rad)",
    "peak_abs_tau_w": "peak |τ_w| (N·m)",
    "settling_time": "settling time (s)",
}


def plot_stability_map(
    ds: Any,
    x: str | None = None,
    y: str | None = None,
    path: Path | None = None,
    min_width: float = 0.0,
) -> Any:
    """Outcome per scenario over two inputs, one panel per controller, boundary drawn.

    Arguments:
    - `ds`: a sweep dataset (`run_sweep`).
    - `x`, `y`: the two inputs (default the first two axes). Grid axes beyond these two are
      summarised as the balanced fraction over the rest.
    - `path`: where to save the PNG (the figure is returned either way).
    - `min_width`: the figure's least width in inches (else 5.2 per controller).

    With the `tracking` verdict in `ds`, balanced runs are split into tracking and
    balanced, not tracking (`TRACKING_OUTCOMES`), and each panel's title gives both
    fractions.
    """
    fig = _stability_map(ds, x, y, min_width, shown=True)
    if path is not None:
        save_figure(fig, path, dpi=120)
    return fig


def _stability_map(ds: Any, x: str | None, y: str | None, min_width: float, shown: bool) -> Any:
    # matplotlib when drawing: `import jaxchair` stays free of it.
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    x, y = map_axes(ds, x, y)
    controllers = list(ds["controller"].values)
    width = max(5.2 * len(controllers), min_width)
    fig = new_figure((width, 4.4), shown)
    axes = fig.subplots(1, len(controllers), squeeze=False, sharey=True)
    tracking = has_tracking(ds)
    names, colors = (TRACKING_OUTCOMES, TRACKING_COLORS) if tracking else (OUTCOMES, OUTCOME_COLORS)
    cmap = ListedColormap(colors)
    norm = BoundaryNorm(np.arange(-0.5, len(names)), cmap.N)
    codes = outcome_codes(ds, tracking)
    grid = "sample" not in ds.dims
    for ax, controller in zip(axes[0], controllers, strict=True):
        sel = codes.sel(controller=controller)
        balanced = ds["balanced"].sel(controller=controller)
        frac = float(balanced.mean())
        if grid and y is not None:
            others = [d for d in sel.dims if d not in (x, y)]
            if others:
                field = balanced.mean(others).transpose(y, x)
                mesh = ax.pcolormesh(
                    ds[x], ds[y], field, cmap="Greys_r", vmin=0, vmax=1, shading="nearest"
                )
                fig.colorbar(mesh, ax=ax, label="balanced fraction over " + ", ".join(others))
            else:
                field = sel.transpose(y, x)
                ax.pcolormesh(ds[x], ds[y], field, cmap=cmap, norm=norm, shading="nearest")
                field = balanced.astype(float).transpose(y, x)
            if 0 < float(field.min()) < 1 or (float(field.min()) == 0 and float(field.max()) > 0):
                ax.contour(ds[x], ds[y], field, levels=[0.5], colors="#1f4e9c", linewidths=1.5)
            ax.set_ylabel(axis_label(ds, y))
        elif y is not None:  # random design: scatter
            ax.scatter(
                ds[x], ds[y], c=sel, cmap=cmap, norm=norm, s=8, edgecolors="#555555", linewidths=0.2
            )
            ax.set_ylabel(axis_label(ds, y))
        else:  # one axis
            ax.scatter(
                ds[x], sel, c=sel, cmap=cmap, norm=norm, s=12, edgecolors="#555555", linewidths=0.3
            )
            ax.set_yticks(range(len(names)), names)
        ax.set_xlabel(axis_label(ds, x))
        heading = f"{CONTROLLER_TITLES.get(controller, controller)}: {frac:.1%} balanced"
        if tracking:
            heading += f", {float(ds['tracking'].sel(controller=controller).mean()):.1%} tracking"
        ax.set_title(heading, fontsize=10)
    handles = [
        Patch(facecolor=c, edgecolor="#555555", label=n) for c, n in zip(colors, names, strict=True)
    ]
    frame_figure(fig, handles, _title(ds))
    return fig


def _renderer(fig: Any) -> Any:
    get = getattr(fig.canvas, "get_renderer", None)
    return get() if get is not None else fig._get_renderer()


def frame_figure(
    fig: Any, handles: list[Any], title: str, fontsize: float = 8, pad: float = 0.08
) -> None:
    """Put a legend of `handles` under the panels and `title` above them, both inside the
    figure, and fit the panels between (`tight_layout` leaves a figure legend out).

    Arguments:
    - `fig`: the figure, its panels drawn.
    - `handles`: the legend's entries, in as many columns as fit the figure's width.
    - `title`: the figure's title, wrapped to the figure's width.
    - `fontsize`: the legend's; `pad`: inches between the figure's edge, the legend or
      title, and the panels.

    Measured with the figure's renderer, so it holds whatever the panel count, the font
    and the label lengths (a one-panel map cannot take five legend columns in a row).
    """
    renderer = _renderer(fig)
    width, height = fig.bbox.width, fig.bbox.height
    margin = pad * fig.dpi
    for ncol in range(len(handles), 0, -1):
        legend = fig.legend(
            handles=handles,
            loc="lower center",
            bbox_to_anchor=(0.5, pad / fig.get_size_inches()[1]),
            ncol=ncol,
            fontsize=fontsize,
            frameon=False,
            borderaxespad=0.0,
        )
        box = legend.get_window_extent(renderer)
        if box.width <= width - 2 * margin or ncol == 1:
            break
        legend.remove()
    text = fig.suptitle(title, fontsize=10)
    for columns in range(len(title), 10, -4):
        if text.get_window_extent(renderer).width <= width - 2 * margin:
            break
        text.set_text(textwrap.fill(title, columns))
    # tight_layout leaves room for the title itself, not for a figure legend.
    fig.tight_layout(rect=(0, (box.y1 + margin) / height, 1, 1))


def _title(ds: Any) -> str:
    """ "Outcome after T = 20 s (omega_d = 20, ...)": the horizon and the fixed inputs."""
    spec = json.loads(ds.attrs.get("spec", "{}"))
    swept = {a["name"] for a in spec.get("grid", []) + spec.get("random", [])}
    # A sweep's scenario inputs default to the paper's Case 1 (`SweepSpec`).
    fixed = {k: v for k, v in PAPER_CASES[1].items() if k not in swept}
    fixed.update(spec.get("fixed", {}))
    fixed = ", ".join(f"{k} = {v:g}" for k, v in sorted(fixed.items()))
    # The horizon is in the spec's [config] table; files before that layout had it on top.
    T = spec.get("config", {}).get("T", spec.get("T", float("nan")))
    return f"Outcome after T = {T:g} s" + (f" ({fixed})" if fixed else "")


def _panel_norm(values: np.ndarray) -> tuple[Any, np.ndarray]:
    """Colour scale of one panel (log when the values span more than three decades) and the
    values to draw: on a log scale zeros are lifted to the smallest positive value, so that
    blank keeps meaning "fell" only."""
    from matplotlib.colors import LogNorm, Normalize  # when drawing, as above

    finite = values[np.isfinite(values)]
    positive = finite[finite > 0]
    if positive.size and positive.max() > 1e3 * positive.min():
        lo, hi = float(positive.min()), float(positive.max())
        return LogNorm(vmin=lo, vmax=hi), np.where(
            np.isfinite(values), np.maximum(values, lo), np.nan
        )
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    return Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1.0), values


def plot_metric_map(
    ds: Any,
    metric: str,
    x: str | None = None,
    y: str | None = None,
    path: Path | None = None,
    mask: str = "fell",
) -> Any:
    """A metric over two inputs per controller, blank where the chair fell.

    Arguments:
    - `ds`, `x`, `y`, `path`: as `plot_stability_map`.
    - `metric`: a SPEC metric name, e.g. `"peak_abs_power_w"`.
    - `mask`: `"fell"` (default) blanks fallen runs; `"unbalanced"` blanks every run that
      is not `balanced` (the numbers of runs that ended well only).

    Each panel has its own colour scale (`viridis`, monotonic in lightness, so it reads in
    greyscale), logarithmic when its values span more than three decades. A panel whose
    metric is zero everywhere (e.g. pendulum quantities of the conventional chair) says so.
    """
    if mask not in ("fell", "unbalanced"):
        raise ValueError(f"plot_metric_map: mask must be 'fell' or 'unbalanced', got {mask!r}")
    fig = _metric_map(ds, metric, x, y, mask, shown=True)
    if path is not None:
        save_figure(fig, path, dpi=120)
    return fig


def _metric_map(ds: Any, metric: str, x: str | None, y: str | None, mask: str, shown: bool) -> Any:
    x, y = map_axes(ds, x, y)
    controllers = list(ds["controller"].values)
    fig = new_figure((5.2 * len(controllers), 4.2), shown)
    axes = fig.subplots(1, len(controllers), squeeze=False, sharey=True)
    keep = ~ds["fell"] if mask == "fell" else ds["balanced"]
    values = ds[metric].where(keep)
    grid = "sample" not in ds.dims
    label = METRIC_LABELS.get(metric, metric)
    for ax, controller in zip(axes[0], controllers, strict=True):
        sel = values.sel(controller=controller)
        if grid and y is not None:
            others = [d for d in sel.dims if d not in (x, y)]
            sel = (sel.median(others) if others else sel).transpose(y, x)
        raw = np.asarray(sel.values, dtype=float)
        ax.set_facecolor("#dddddd")
        ax.set_xlabel(axis_label(ds, x))
        ax.set_ylabel(axis_label(ds, y) if y is not None else label)
        ax.set_title(f"{CONTROLLER_TITLES.get(controller, controller)}", fontsize=10)
        finite = raw[np.isfinite(raw)]
        if finite.size and np.all(finite == 0):
            ax.text(
                0.5,
                0.5,
                f"{metric} = 0 everywhere\n(not applicable)",
                transform=ax.transAxes,
                ha="center",
                va="center",
            )
            ax.set_xlim(float(ds[x].min()), float(ds[x].max()))
            if y is not None:
                ax.set_ylim(float(ds[y].min()), float(ds[y].max()))
            continue
        norm, shown = _panel_norm(raw)
        if grid and y is not None:
            mesh = ax.pcolormesh(ds[x], ds[y], shown, cmap="viridis", norm=norm, shading="nearest")
        elif y is not None:
            mesh = ax.scatter(ds[x], ds[y], c=shown, cmap="viridis", norm=norm, s=8)
        else:
            mesh = ax.scatter(ds[x], shown, c=shown, cmap="viridis", norm=norm, s=10)
        fig.colorbar(mesh, ax=ax, label=label)
    blank = "the chair fell" if mask == "fell" else "not balanced"
    fig.suptitle(f"{label}; grey: {blank}", fontsize=10)
    fig.tight_layout()
    return fig


def sweep_summary_lines(ds: Any) -> list[str]:
    """One line per controller: balanced, tracking (where the dataset has it), fell and
    diverged fractions, and the median energy of balanced runs."""
    lines = []
    for controller in ds["controller"].values:
        sub = ds.sel(controller=controller)
        n = int(sub["balanced"].size)
        balanced = int(sub["balanced"].sum())
        fell = int(sub["fell"].sum())
        diverged = int(sub["diverged"].sum())
        energy = sub["energy_w"].where(sub["balanced"])
        median = float(energy.median()) if balanced else float("nan")
        tracking = ""
        if has_tracking(ds):
            count = int(sub["tracking"].sum())
            tracking = f"tracking {count / n:.1%} ({count}/{n}), "
        lines.append(
            f"{controller}: balanced {balanced / n:.1%} ({balanced}/{n}), {tracking}"
            f"fell {fell / n:.1%}, diverged {diverged / n:.1%}, "
            f"median energy_w of balanced runs {median:.1f} J"
        )
    return lines


SWEEP_METRIC_MAPS = ("peak_abs_power_w", "energy_w", "max_abs_theta_p")
SWEEP_FIGURE_FILES = (
    "stability_map.png",
    *(f"map_{metric}.png" for metric in SWEEP_METRIC_MAPS),
    "summary.txt",
)
"""The files `write_sweep_figures` (and so `jaxchair plot`) writes in a folder."""


def render_sweep_figures(ds: Any, x: str | None = None, y: str | None = None) -> dict[str, bytes]:
    """The standard pictures of a sweep and its `summary.txt`, in memory: file name
    (`SWEEP_FIGURE_FILES`) -> content. `jaxchair plot` knows what it will write before it
    writes anything (its folder record, `jaxchair.cli.plot`).

    Arguments:
    - `ds`: a sweep dataset; `x`, `y`: the maps' axes, as `plot_stability_map`.
    """

    def png(fig: Any) -> bytes:
        buffer = io.BytesIO()
        fig.savefig(buffer, dpi=120, format="png")
        return buffer.getvalue()

    # Bare figures: these go to files only, so no pyplot is loaded or left holding them.
    files = {"stability_map.png": png(_stability_map(ds, x, y, 0.0, shown=False))}
    for metric in SWEEP_METRIC_MAPS:
        files[f"map_{metric}.png"] = png(_metric_map(ds, metric, x, y, "fell", shown=False))
    files["summary.txt"] = ("\n".join(sweep_summary_lines(ds)) + "\n").encode("utf-8")
    return files


def write_sweep_figures(
    ds: Any, out: Path, x: str | None = None, y: str | None = None
) -> list[Path]:
    """The standard pictures of a sweep plus `summary.txt` (`render_sweep_figures`),
    written into the folder `out` (`write_files`); returns the paths written.

    Arguments:
    - `ds`: a sweep dataset; `out`: the folder; `x`, `y`: the maps' axes.
    """
    return write_files(out, render_sweep_figures(ds, x, y))
