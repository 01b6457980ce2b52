"""The tuning's pictures: held-out maps of gain sets side by side, and the search history."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from jaxchair.plotting._maps import frame_figure
from jaxchair.plotting._outcomes import (
    has_tracking,
    limit_outcome_codes,
    limit_outcomes,
)
from jaxchair.plotting._style import axis_label, map_axes, new_figure, save_figure


def plot_tuning_maps(datasets: dict[str, Any], objective: Any, path: Path | None = None) -> Any:
    """Held-out maps of several gain sets side by side (e.g. paper, tuned, baseline).

    Arguments:
    - `datasets`: label -> a one-controller grid sweep over two inputs (`run_sweep`).
    - `objective`: anything with `tau_w_max` and `tau_p_max` (a `TuneObjective`): a run is
      only "balanced within limits" if its peak torques stay within them.
    - `path`: where to save the PNG.

    With the `tracking` verdict in every dataset, balanced runs within limits are split
    into tracking and balanced, not tracking (`TUNING_TRACKING_OUTCOMES`), and each panel's
    title gives both fractions within limits, as the stability map does.
    """
    # matplotlib when drawing: `import jaxchair` stays free of it.
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    tracking = all(has_tracking(ds) for ds in datasets.values())
    names, colors = limit_outcomes(tracking)
    fig = new_figure((4.6 * len(datasets), 4.4))
    axes = fig.subplots(1, len(datasets), squeeze=False, sharey=True)
    cmap = ListedColormap(colors)
    norm = BoundaryNorm(np.arange(-0.5, len(names)), cmap.N)
    for ax, (label, ds) in zip(axes[0], datasets.items(), strict=True):
        ds = ds.isel(controller=0)
        x, y = map_axes(ds, None, None)
        codes = limit_outcome_codes(ds, objective.tau_w_max, objective.tau_p_max, tracking)
        ax.pcolormesh(
            ds[x].values,
            ds[y].values,
            codes.transpose(y, x).values,
            cmap=cmap,
            norm=norm,
            shading="nearest",
        )
        within = float((codes <= int(tracking)).mean())
        heading = f"{label}: {100 * within:.1f} % balanced within limits"
        if tracking:
            heading += f",\n{100 * float((codes == 0).mean()):.1f} % tracking within limits"
        ax.set_title(heading, fontsize=10)
        ax.set_xlabel(axis_label(ds, x))
    axes[0][0].set_ylabel(axis_label(next(iter(datasets.values())), y))
    handles = [
        Patch(facecolor=c, edgecolor="0.5", label=n) for c, n in zip(colors, names, strict=True)
    ]
    # The legend in as many columns as fit, and the title wrapped, both inside the figure.
    frame_figure(
        fig,
        handles,
        f"Held-out grid, limits |τ_w| ≤ {objective.tau_w_max:g} N·m, |τ_p| ≤ "
        f"{objective.tau_p_max:g} N·m",
    )
    if path is not None:
        save_figure(fig, path, dpi=120)
    return fig


def plot_tuning_history(histories: dict[str, list[dict]], path: Path | None = None) -> Any:
    """Objective and validation fraction against simulated scenario-steps, per method.

    Arguments:
    - `histories`: label -> a `TuneResult.history`.
    - `path`: where to save the PNG.
    """
    fig = new_figure((7.5, 6.0))
    top, bottom = fig.subplots(2, 1, sharex=True)
    for label, history in histories.items():
        train = [(r["scenario_steps"], r["objective"]) for r in history if "objective" in r]
        val = [
            (r["scenario_steps"], r["val_objective"], r["val_balanced_within_limits"])
            for r in history
            if "val_objective" in r
        ]
        (line,) = top.plot(*zip(*train, strict=True), lw=0.8, alpha=0.5, label=f"{label}: batch")
        steps, vobj, vfrac = zip(*val, strict=True)
        top.plot(steps, vobj, "o-", color=line.get_color(), label=f"{label}: validation")
        bottom.plot(steps, vfrac, "o-", color=line.get_color(), label=label)
    top.set_yscale("log")
    top.set_ylabel("objective")
    top.legend(fontsize=8)
    bottom.set_ylabel("validation: balanced within limits")
    bottom.set_xlabel("simulated training scenario-steps")
    bottom.legend(fontsize=8)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path, dpi=120)
    return fig
