"""Outcome maps in a grid of panels (rows × columns of sweeps), as
`experiments/comparison_study.py` draws them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from jaxchair.plotting._outcomes import (
    has_tracking,
    limit_outcome_codes,
    limit_outcomes,
)
from jaxchair.plotting._style import axis_label, new_figure, save_figure


def plot_outcome_grid(
    panels: dict[str, dict[str, Any]],
    tau_w_max: float,
    tau_p_max: float,
    path: Path | None = None,
    title: str | None = None,
    missing: str = "not run",
    panel_size: tuple[float, float] = (2.6, 2.2),
    axis_labels: tuple[str, str] | None = None,
) -> Any:
    """Outcome maps in a grid of panels: rows × columns of one-controller sweeps.

    Arguments:
    - `panels`: row label -> column label -> a one-controller grid sweep over two inputs
      (`run_sweep`, size-1 extra dimensions allowed), or `None` for a panel with no run
      (drawn as a note saying `missing`). Every row should have the same columns.
    - `tau_w_max`, `tau_p_max`: the torque limits (N·m) that split "balanced within
      limits" from "balanced, over a torque limit" (`limit_outcome_codes`).
    - `path`: where to save the PNG; `title`: the figure's title.
    - `panel_size`: inches per panel (width, height).
    - `axis_labels`: (x, y) axis labels; default the inputs' long names and units.

    Each panel's title gives its balanced and balanced-within-limits fractions. With the
    `tracking` verdict in every sweep, balanced runs within limits are split into tracking
    and balanced, not tracking (`TUNING_TRACKING_OUTCOMES`), and the titles give the
    tracking fraction too, as the stability map does.
    """
    # matplotlib when drawing: `import jaxchair` stays free of it.
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    rows = list(panels)
    columns = list(dict.fromkeys(c for r in rows for c in panels[r]))
    fig = new_figure((panel_size[0] * len(columns) + 0.8, panel_size[1] * len(rows) + 1.0))
    axes = fig.subplots(len(rows), len(columns), squeeze=False, sharex=True, sharey=True)
    tracking = all(
        has_tracking(ds) for row in panels.values() for ds in row.values() if ds is not None
    )
    names, colors = limit_outcomes(tracking)
    cmap = ListedColormap(colors)
    norm = BoundaryNorm(np.arange(-0.5, len(names)), cmap.N)
    labels = axis_labels
    for i, row in enumerate(rows):
        for j, column in enumerate(columns):
            ax = axes[i, j]
            ds = panels[row].get(column)
            if i == 0:
                ax.set_title(column, fontsize=10, fontweight="bold", pad=14)
            if ds is None:
                ax.text(0.5, 0.5, missing, transform=ax.transAxes, ha="center", va="center")
                ax.set_facecolor("#eeeeee")
                continue
            ds = ds.isel(controller=0) if "controller" in ds.dims else ds
            x, y = [d for d in ds["balanced"].dims if ds.sizes[d] > 1][:2]
            extra = {d: 0 for d in ds["balanced"].dims if d not in (x, y)}
            ds = ds.isel(extra)
            codes = limit_outcome_codes(ds, tau_w_max, tau_p_max, tracking)
            field = (ds[x].values, ds[y].values, codes.transpose(y, x).values)
            ax.pcolormesh(*field, cmap=cmap, norm=norm, shading="nearest")
            balanced = float(ds["balanced"].mean())
            within = float((codes <= int(tracking)).mean())
            tracks = f"{float(ds['tracking'].mean()):.0%} tracking, " if tracking else ""
            ax.text(
                0.5,
                1.02,
                f"{balanced:.0%} balanced, {tracks}{within:.0%} within limits",
                transform=ax.transAxes,
                ha="center",
                va="bottom",
                fontsize=7,
            )
            labels = labels or (axis_label(ds, x), axis_label(ds, y))
    for i, row in enumerate(rows):
        axes[i, 0].set_ylabel(f"{row}\n{labels[1] if labels else ''}", fontsize=8)
    for j in range(len(columns)):
        axes[-1, j].set_xlabel(labels[0] if labels else "", fontsize=8)
    handles = [
        Patch(facecolor=c, edgecolor="0.5", label=n) for c, n in zip(colors, names, strict=True)
    ]
    ncol = len(handles) if len(columns) >= 4 else 3
    fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    heading = (title + "\n" if title else "") + (
        f"limits |τ_w| ≤ {tau_w_max:g} N·m, |τ_p| ≤ {tau_p_max:g} N·m"
    )
    # The heading and the legend as figure text, in room tight_layout leaves for them.
    height = fig.get_size_inches()[1]
    fig.text(0.5, 1 - 0.08 / height, heading, ha="center", va="top", fontsize=10)
    top = 1 - (0.15 + 0.19 * (heading.count("\n") + 1)) / height
    rows_of_legend = -(-len(handles) // ncol)
    bottom = (0.25 + 0.2 * rows_of_legend) / height
    fig.tight_layout(rect=(0, bottom, 1, top))
    if path is not None:
        save_figure(fig, path, dpi=110)
    return fig
