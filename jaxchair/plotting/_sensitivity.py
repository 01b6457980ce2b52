"""The sensitivity analysis's picture: each input's Sobol' indices, one panel per output."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from jaxchair.plotting._style import CONTROLLER_TITLES, new_figure, save_figure


def _input_label(ds: Any, name: str) -> str:
    """ "long name [units]" of the input `name` from its coordinate's attributes in the
    runs `ds` (a sweep sets both), the bare long name where it has no units."""
    attrs = ds[name].attrs if name in ds.variables else {}
    long = attrs.get("long_name", name)
    unit = attrs.get("units", "1")
    return f"{long} [{unit}]" if unit != "1" else long


def plot_indices(result: Any, controller: str, path: str | Path | None = None) -> Any:
    """Total (light) and first-order (dark) indices of each input with their confidence
    intervals, one panel per output, side by side; returns the figure.

    Arguments:
    - `result`: the analysis (a `jaxchair.studies.sensitivity.SensitivityResult`).
    - `controller`: whose indices.
    - `path`: where to save it (PNG), if given.
    """
    spec = result.spec
    names = list(spec.names)
    outputs = spec.outputs
    fig = new_figure((2.0 + 2.9 * len(outputs), 1.6 + 0.42 * max(len(names), 3)))
    axes = fig.subplots(1, len(outputs), squeeze=False, sharey=True)
    y = np.arange(len(names))
    for ax, output in zip(axes[0], outputs, strict=True):
        values = result.indices[controller][output]
        info = result.outputs[controller][output]
        for key, colour, offset in (("ST", "#9ecae1", 0.19), ("S1", "#08519c", -0.19)):
            est = np.array([values[n][key] for n in names])
            conf = np.array([values[n][f"{key}_conf"] for n in names])
            ax.barh(
                y + offset,
                np.nan_to_num(est),
                height=0.36,
                xerr=np.nan_to_num(conf),
                color=colour,
                ecolor="#444444",
                capsize=2,
                label={"ST": "total ST", "S1": "first-order S1"}[key],
            )
        ax.axvline(0.0, color="#555555", linewidth=0.6)
        ax.set_xlim(-0.1, 1.1)
        title = output + (f" | {spec.condition}" if spec.condition else "")
        ax.set_title(f"{title}\n{info['blocks']} of {spec.samples} blocks", fontsize=9)
        if info["note"]:
            note = "undefined:\n" + textwrap.fill(info["note"], 28)
            ax.text(0.5, 0.5, note, transform=ax.transAxes, ha="center", va="center", fontsize=7)
        ax.set_xlabel("Sobol' index")
        ax.grid(True, axis="x", alpha=0.3)
    axes[0][0].set_yticks(y, [_input_label(result.dataset, n) for n in names], fontsize=8)
    axes[0][0].invert_yaxis()
    axes[0][-1].legend(fontsize=7, loc="lower right")
    runs = result.dataset.sel(controller=controller)
    fraction = float(np.mean(runs["balanced"].values))
    tracking = (
        f", {float(np.mean(runs['tracking'].values)):.1%} tracking" if "tracking" in runs else ""
    )
    fig.suptitle(
        f"{CONTROLLER_TITLES.get(controller, controller)}: Sobol' indices over "
        f"{spec.n_runs} runs ({fraction:.1%} balanced{tracking}; bars: "
        f"{spec.conf_level:.0%} bootstrap CI)",
        fontsize=10,
    )
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path, dpi=120)
    return fig
