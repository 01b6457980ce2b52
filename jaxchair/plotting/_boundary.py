"""The bisection boundary (`find_boundary`) drawn over a stability map."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from jaxchair.plotting._maps import plot_stability_map
from jaxchair.plotting._style import map_axes, save_figure


def plot_boundary(
    ax: Any,
    ds: Any,
    controller: str | None = None,
    x: str | None = None,
    y: str | None = None,
    **style: Any,
) -> list[Any]:
    """Overlay the transitions `find_boundary` found on a map panel (e.g. `plot_stability_map`'s).

    Arguments:
    - `ax`: the matplotlib axes to draw on.
    - `ds`: a boundary dataset (`find_boundary`) with one line axis (select the others
      first, e.g. `ds.sel(omega_d=10.0)`).
    - `controller`: which controller's boundary (default: the only one in `ds`).
    - `x`, `y`: the map's axes, as given to `plot_stability_map` (default the grid's first
      two axes, as there): one is the line axis, the other the search axis.
    - `style`: matplotlib keywords for the markers (colour, marker size, label, ...).

    Every transition is a marker at its bracket midpoint (within `tol / 2`); markers of
    lines marked `may_have_missed` are hollow. Returns the artists drawn.
    """
    if controller is None:
        names = list(ds["controller"].values)
        if len(names) != 1:
            raise ValueError(f"plot_boundary: choose a controller, one of {names}")
        controller = names[0]
    sub = ds.sel(controller=controller)
    search = ds.attrs["search_axis"]
    lines = [d for d in sub["boundary"].dims if d != "transition"]
    if len(lines) != 1:
        raise ValueError(
            f"plot_boundary: needs exactly one line axis, got {lines}; select the others first"
        )
    line = lines[0]
    x, y = map_axes(ds, x, y)
    if {x, y} != {line, search}:
        raise ValueError(
            f"plot_boundary: the map's axes {x!r}, {y!r} must be the line axis {line!r} and "
            f"the search axis {search!r}"
        )
    where = np.asarray(sub["boundary"].transpose(line, "transition").values, dtype=float)
    at = np.broadcast_to(np.asarray(sub[line].values, dtype=float)[:, None], where.shape)
    flagged = np.broadcast_to(np.asarray(sub["may_have_missed"].values)[:, None], where.shape)
    color = style.pop("color", "#2a9d8f")
    options = {
        "marker": "o",
        "markersize": 3,
        "linestyle": "none",
        "label": f"boundary (bisection, ±{ds.attrs['tol'] / 2:g})",
        **style,
    }
    artists = []
    for hollow in (False, True):
        keep = np.isfinite(where) & (flagged == hollow)
        if not keep.any():
            continue
        px, py = (at[keep], where[keep]) if y == search else (where[keep], at[keep])
        face = "none" if hollow else color
        label = options["label"] + (", may have missed some" if hollow else "")
        artists += ax.plot(px, py, **{**options, "label": label}, color=color, markerfacecolor=face)
    return artists


def plot_boundary_map(
    ds: Any,
    map_ds: Any | None = None,
    x: str | None = None,
    y: str | None = None,
    path: Path | None = None,
) -> Any:
    """A stability map with the bisection boundary overlaid on each controller's panel.

    Arguments:
    - `ds`: a boundary dataset (`find_boundary`) with one line axis.
    - `map_ds`: the sweep to draw the map from (e.g. a dense grid); default the boundary's
      own coarse scan.
    - `x`, `y`, `path`: as `plot_stability_map`.
    """
    map_ds = ds if map_ds is None else map_ds
    x, y = map_axes(map_ds, x, y)
    # At least 7.5 in wide: room for the boundary's own legend in a single panel.
    fig = plot_stability_map(map_ds, x, y, min_width=7.5)
    controllers = list(map_ds["controller"].values)
    for ax, controller in zip(fig.axes, controllers, strict=False):
        if controller in ds["controller"].values:
            plot_boundary(ax, ds, controller, x, y)
            if ax.get_legend_handles_labels()[0]:  # no transition found: nothing to label
                ax.legend(loc="upper right", fontsize=7)
    if path is not None:
        save_figure(fig, path, dpi=120)
    return fig
