"""Pictures: the counterparts of the paper's Figures 2–21 and an overview.

Figures are written to files with whatever backend matplotlib has; importing this module
leaves the caller's backend alone (the command line picks Agg). Line styles differ as well
as colours, so the figures read in greyscale.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

STYLE = {
    "hsmc": {"color": "#1f4e9c", "linestyle": "-", "label": "CM (HSMC)"},
    "qsmc": {"color": "#d1495b", "linestyle": "--", "label": "PM (QSMC)"},
}
_EXTRA_STYLES = [
    {"color": "#222222", "linestyle": "-"},
    {"color": "#d1495b", "linestyle": "--"},
    {"color": "#2a9d8f", "linestyle": ":"},
]


def series(run: Any, key: str, index: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(t, values) of a recorded quantity, cut at the fall (frozen samples are dropped)."""
    traj = run.trajectory
    values = np.asarray(traj[key])
    if index is not None:
        values = values[:, index]
    alive = np.asarray(traj["alive"], dtype=bool)
    return np.asarray(traj["t"])[alive], values[alive]


def _horizon(run: Any) -> float:
    t = np.asarray(run.trajectory["t"])
    return float(t[-1] + (t[1] - t[0])) if t.size > 1 else 1.0


def _mark_fall(ax: Any, run: Any, style: dict, slot: int = 0) -> None:
    t_fall = run.metrics["t_fall"]
    if np.isfinite(t_fall):
        ax.axvline(t_fall, color=style["color"], linestyle=":", linewidth=1)
        left_half = t_fall < 0.5 * _horizon(run)
        ax.annotate(
            f" {style['label']} falls, t = {t_fall:.2f} s ",
            xy=(t_fall, 0.95 - 0.1 * slot),
            xycoords=("data", "axes fraction"),
            ha="left" if left_half else "right",
            va="top",
            fontsize=8,
            color=style["color"],
        )


def _finish_axes(ax: Any, runs: Sequence[Any], values: list[np.ndarray]) -> None:
    """Full horizon on x; symlog on y where a few spikes (e.g. just before a fall) would
    flatten everything else."""
    ax.set_xlim(0.0, max(_horizon(r) for r in runs))
    data = np.abs(np.concatenate([v for v in values if v.size])) if values else np.array([])
    if data.size:
        typical = float(np.percentile(data, 99))
        if typical > 0 and data.max() > 50 * typical:
            ax.set_yscale("symlog", linthresh=typical)


def _compare(ax: Any, runs: Sequence[Any], key: str, index: int | None, ylabel: str) -> None:
    plotted = []
    for slot, run in enumerate(runs):
        style = STYLE[run.controller]
        t, v = series(run, key, index)
        ax.plot(
            t,
            v,
            linewidth=1,
            color=style["color"],
            linestyle=style["linestyle"],
            label=style["label"],
        )
        plotted.append(v)
        _mark_fall(ax, run, style, slot)
    _finish_axes(ax, runs, plotted)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def _surfaces(ax: Any, run: Any) -> None:
    names = [n for n in ("sigma1", "sigma2", "sigma_s") if n in run.trajectory]
    labels = {"sigma1": "σ1 (pitch)", "sigma2": "σ2 (wheel)", "sigma_s": "σs (second layer)"}
    plotted = []
    for name, style in zip(names, _EXTRA_STYLES, strict=False):
        t, v = series(run, name)
        ax.plot(t, v, linewidth=1, label=labels[name], **style)
        plotted.append(v)
    _mark_fall(ax, run, STYLE[run.controller])
    _finish_axes(ax, [run], plotted)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("sliding surface")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def save_figure(fig: Any, path: str | Path, dpi: float = 120) -> None:
    """`fig.savefig(path)`, written whole (`atomic_path`): never a half-written picture, and
    never through a link to a file elsewhere. The format is `path`'s suffix (PNG if none).

    Arguments:
    - `fig`: the figure; `path`: the file; `dpi`: its resolution.
    """
    from jaxchair.io._store import atomic_path

    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=fmt)


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return path


def plot_case_figures(
    case: int, runs: dict[str, Any], out_dir: Path, first_number: int
) -> list[Path]:
    """Counterparts of the paper's ten figures of one case (Figs. 2–11 or 12–21).

    Arguments:
    - `case`: the paper's case number (for titles).
    - `runs`: controller name (`"hsmc"`, `"qsmc"`) -> run with `.trajectory` and `.metrics`.
    - `out_dir`: folder for the PNGs.
    - `first_number`: the paper's number of the first figure (2 for Case 1, 12 for Case 2).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    both = [runs[c] for c in ("hsmc", "qsmc") if c in runs]
    pm = runs.get("qsmc")
    cm = runs.get("hsmc")
    panels: list[tuple[str, str, Any]] = [
        (
            "pitch_angle",
            "Pitch angle",
            lambda ax: _compare(ax, both, "q", 0, "pitch angle θ_b (rad)"),
        ),
        (
            "pitch_rate",
            "Pitch angular velocity",
            lambda ax: _compare(ax, both, "dq", 0, "pitch rate θ̇_b (rad/s)"),
        ),
        (
            "wheel_speed",
            "Wheel angular velocity",
            lambda ax: _compare(ax, both, "dq", 1, "wheel speed θ̇_w (rad/s)"),
        ),
        ("sliding_surfaces_cm", "Sliding surfaces, CM (HSMC)", lambda ax: _surfaces(ax, cm)),
        ("sliding_surfaces_pm", "Sliding surfaces, PM (QSMC)", lambda ax: _surfaces(ax, pm)),
        (
            "wheel_torque",
            "Input torque of the wheels",
            lambda ax: _compare(ax, both, "tau", 0, "wheel torque τ_w (N·m)"),
        ),
        (
            "wheel_power",
            "Input power of the wheels",
            lambda ax: _compare(ax, both, "power", 0, "wheel power P_w (W)"),
        ),
        (
            "pendulum_torque",
            "Input torque of the movable mechanism",
            lambda ax: _compare(ax, [pm], "tau", 1, "pendulum torque τ_p (N·m)"),
        ),
        (
            "pendulum_power",
            "Input power of the movable mechanism",
            lambda ax: _compare(ax, [pm], "power", 1, "pendulum power P_p (W)"),
        ),
        (
            "pendulum_angle",
            "Movable mechanism angle",
            lambda ax: _compare(ax, [pm], "q", 2, "pendulum angle θ_p (rad)"),
        ),
    ]
    paths = []
    for offset, (slug, title, draw) in enumerate(panels):
        number = first_number + offset
        if ("_cm" in slug and cm is None) or (("pendulum" in slug or "_pm" in slug) and pm is None):
            continue
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        draw(ax)
        ax.set_title(f"Fig. {number} (Case {case}): {title}", fontsize=10)
        paths.append(_save(fig, out_dir / f"fig{number:02d}_{slug}.png"))
    return paths


def plot_overview(runs_by_case: dict[int, dict[str, Any]], path: Path) -> Path:
    """One picture of the reproduction: pitch, wheel speed, wheel power, pendulum angle per case."""
    cases = sorted(runs_by_case)
    rows = [
        ("q", 0, "θ_b (rad)"),
        ("dq", 1, "θ̇_w (rad/s)"),
        ("power", 0, "P_w (W)"),
        ("q", 2, "θ_p (rad)"),
    ]
    fig, axes = plt.subplots(
        len(rows), len(cases), figsize=(5.5 * len(cases), 9), squeeze=False, sharex="col"
    )
    for j, case in enumerate(cases):
        runs = runs_by_case[case]
        for i, (key, index, label) in enumerate(rows):
            ax = axes[i, j]
            chosen = (
                [runs["qsmc"]]
                if (key == "q" and index == 2)
                else [runs[c] for c in ("hsmc", "qsmc") if c in runs]
            )
            _compare(ax, chosen, key, index, label)
            if i < len(rows) - 1:
                ax.set_xlabel("")
        axes[0, j].set_title(f"Case {case}")
    fig.suptitle("jaxchair reproduction: conventional (HSMC) vs pendulum (QSMC) wheelchair")
    path.parent.mkdir(parents=True, exist_ok=True)
    return _save(fig, path)


# --- sweep maps ---------------------------------------------------------------------------

OUTCOMES = ("balanced", "upright, not settled", "pendulum overrun", "fell", "diverged")
# Light to dark, so the categories read in greyscale too.
OUTCOME_COLORS = ("#f7f7f7", "#fee08b", "#f46d43", "#8e0152", "#000000")
TRACKING_OUTCOMES = ("tracking", "balanced, not tracking", *OUTCOMES[1:])
"""The stability map's categories of a dataset with the `tracking` verdict (SPEC)."""
TRACKING_COLORS = ("#f7f7f7", "#d9e9f5", *OUTCOME_COLORS[1:])
CONTROLLER_TITLES = {
    "hsmc": "CM + HSMC",
    "qsmc": "PM + QSMC",
    "lqr_cm": "CM + LQR",
    "lqr_pm": "PM + LQR",
}
METRIC_LABELS = {
    "peak_abs_power_w": "peak |P_w| (W)",
    "energy_w": "∫|P_w| dt (J)",
    "max_abs_theta_p": "max |θ_p| (rad)",
    "peak_abs_tau_w": "peak |τ_w| (N·m)",
    "settling_time": "settling time (s)",
}


def has_tracking(ds: Any) -> bool:
    """Whether `ds` holds the `tracking` verdict (datasets written before it do not)."""
    return "tracking" in ds.data_vars


def outcome_codes(ds: Any, tracking: bool | None = None) -> Any:
    """One integer per scenario, by the first that applies from the worst: diverged, fell,
    pendulum overrun, upright but outside the balance band at T, balanced.

    Arguments:
    - `ds`: a sweep dataset.
    - `tracking`: split balanced into tracking (0) and balanced, not tracking (1), so the
      codes index `TRACKING_OUTCOMES`; default where `ds` has the verdict. Without it the
      codes index `OUTCOMES`: 0 balanced, 1 upright but not settled, 2 pendulum overrun,
      3 fell, 4 diverged.
    """
    tracking = has_tracking(ds) if tracking is None else tracking
    code = (~ds["balanced"]).astype(int)
    if tracking:
        code = (code + 1).where(~ds["tracking"], 0)
    base = int(tracking)
    code = code.where(~ds["pendulum_overrun"], base + 2)
    code = code.where(~ds["fell"], base + 3)
    return code.where(~ds["diverged"], base + 4)


def _axis_label(ds: Any, name: str) -> str:
    attrs = ds[name].attrs
    return f"{attrs.get('long_name', name)} ({attrs.get('units', '')})"


def _map_axes(ds: Any, x: str | None, y: str | None) -> tuple[str, str | None]:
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
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    x, y = _map_axes(ds, x, y)
    controllers = list(ds["controller"].values)
    width = max(5.2 * len(controllers), min_width)
    fig, axes = plt.subplots(1, len(controllers), figsize=(width, 4.4), squeeze=False, sharey=True)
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
            ax.set_ylabel(_axis_label(ds, y))
        elif y is not None:  # random design: scatter
            ax.scatter(
                ds[x], ds[y], c=sel, cmap=cmap, norm=norm, s=8, edgecolors="#555555", linewidths=0.2
            )
            ax.set_ylabel(_axis_label(ds, y))
        else:  # one axis
            ax.scatter(
                ds[x], sel, c=sel, cmap=cmap, norm=norm, s=12, edgecolors="#555555", linewidths=0.3
            )
            ax.set_yticks(range(len(names)), names)
        ax.set_xlabel(_axis_label(ds, x))
        heading = f"{CONTROLLER_TITLES.get(controller, controller)}: {frac:.1%} balanced"
        if tracking:
            heading += f", {float(ds['tracking'].sel(controller=controller).mean()):.1%} tracking"
        ax.set_title(heading, fontsize=10)
    handles = [
        Patch(facecolor=c, edgecolor="#555555", label=n) for c, n in zip(colors, names, strict=True)
    ]
    frame_figure(fig, handles, _title(ds))
    if path is not None:
        save_figure(fig, path, dpi=120)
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
    import textwrap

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
    import json

    from jaxchair.studies.spec import SCENARIO_DEFAULTS

    spec = json.loads(ds.attrs.get("spec", "{}"))
    swept = {a["name"] for a in spec.get("grid", []) + spec.get("random", [])}
    fixed = {k: v for k, v in SCENARIO_DEFAULTS.items() if k not in swept}
    fixed.update(spec.get("fixed", {}))
    fixed = ", ".join(f"{k} = {v:g}" for k, v in sorted(fixed.items()))
    # The horizon is in the spec's [config] table; files before that layout had it on top.
    T = spec.get("config", {}).get("T", spec.get("T", float("nan")))
    return f"Outcome after T = {T:g} s" + (f" ({fixed})" if fixed else "")


def _panel_norm(values: np.ndarray) -> tuple[Any, np.ndarray]:
    """Colour scale of one panel (log when the values span more than three decades) and the
    values to draw: on a log scale zeros are lifted to the smallest positive value, so that
    blank keeps meaning "fell" only."""
    from matplotlib.colors import LogNorm, Normalize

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
    x, y = _map_axes(ds, x, y)
    controllers = list(ds["controller"].values)
    fig, axes = plt.subplots(
        1, len(controllers), figsize=(5.2 * len(controllers), 4.2), squeeze=False, sharey=True
    )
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
        ax.set_xlabel(_axis_label(ds, x))
        ax.set_ylabel(_axis_label(ds, y) if y is not None else label)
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
    if path is not None:
        save_figure(fig, path, dpi=120)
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
    import io

    def png(fig: Any) -> bytes:
        buffer = io.BytesIO()
        fig.savefig(buffer, dpi=120, format="png")
        plt.close(fig)
        return buffer.getvalue()

    files = {"stability_map.png": png(plot_stability_map(ds, x, y))}
    for metric in SWEEP_METRIC_MAPS:
        files[f"map_{metric}.png"] = png(plot_metric_map(ds, metric, x, y))
    files["summary.txt"] = ("\n".join(sweep_summary_lines(ds)) + "\n").encode("utf-8")
    return files


def write_files(out: Path, files: dict[str, bytes]) -> list[Path]:
    """Write each `name -> content` of `files` into the folder `out` (created if needed),
    each whole (`atomic_path`: never half-written, never through a link); the paths."""
    from jaxchair.io._store import atomic_path

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, content in files.items():
        with atomic_path(out / name) as tmp:
            tmp.write_bytes(content)
        paths.append(out / name)
    return paths


def write_sweep_figures(
    ds: Any, out: Path, x: str | None = None, y: str | None = None
) -> list[Path]:
    """The standard pictures of a sweep plus `summary.txt` (`render_sweep_figures`),
    written into the folder `out` (`write_files`); returns the paths written.

    Arguments:
    - `ds`: a sweep dataset; `out`: the folder; `x`, `y`: the maps' axes.
    """
    return write_files(out, render_sweep_figures(ds, x, y))


# --- boundaries (find_boundary) -------------------------------------------------------------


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
    x, y = _map_axes(ds, x, y)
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
    x, y = _map_axes(map_ds, x, y)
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


TUNING_OUTCOMES = ("balanced within limits", "balanced, over a torque limit", *OUTCOMES[1:])
TUNING_COLORS = ("#f7f7f7", "#abd9e9", *OUTCOME_COLORS[1:])


def plot_tuning_maps(datasets: dict[str, Any], objective: Any, path: Path | None = None) -> Any:
    """Held-out maps of several gain sets side by side (e.g. paper, tuned, baseline).

    Arguments:
    - `datasets`: label -> a one-controller grid sweep over two inputs (`run_sweep`).
    - `objective`: anything with `tau_w_max` and `tau_p_max` (a `TuneObjective`): a run is
      only "balanced within limits" if its peak torques stay within them.
    - `path`: where to save the PNG.
    """
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    fig, axes = plt.subplots(
        1, len(datasets), figsize=(4.6 * len(datasets), 4.4), squeeze=False, sharey=True
    )
    cmap = ListedColormap(TUNING_COLORS)
    norm = BoundaryNorm(np.arange(-0.5, len(TUNING_OUTCOMES)), cmap.N)
    for ax, (label, ds) in zip(axes[0], datasets.items(), strict=True):
        ds = ds.isel(controller=0)
        x, y = _map_axes(ds, None, None)
        codes = limit_outcome_codes(ds, objective.tau_w_max, objective.tau_p_max)
        within = float((codes == 0).mean())
        ax.pcolormesh(
            ds[x].values,
            ds[y].values,
            codes.transpose(y, x).values,
            cmap=cmap,
            norm=norm,
            shading="nearest",
        )
        ax.set_title(f"{label}: {100 * within:.1f} % balanced within limits", fontsize=10)
        ax.set_xlabel(_axis_label(ds, x))
    axes[0][0].set_ylabel(_axis_label(next(iter(datasets.values())), y))
    handles = [
        Patch(facecolor=c, edgecolor="0.5", label=n)
        for c, n in zip(TUNING_COLORS, TUNING_OUTCOMES, strict=True)
    ]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle(
        f"Held-out grid, limits |τ_w| ≤ {objective.tau_w_max:g} N·m, |τ_p| ≤ "
        f"{objective.tau_p_max:g} N·m",
        fontsize=11,
    )
    fig.tight_layout(rect=(0, 0.07, 1, 0.95))
    if path is not None:
        save_figure(fig, path, dpi=120)
    return fig


def plot_tuning_history(histories: dict[str, list[dict]], path: Path | None = None) -> Any:
    """Objective and validation fraction against simulated scenario-steps, per method.

    Arguments:
    - `histories`: label -> a `TuneResult.history`.
    - `path`: where to save the PNG.
    """
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True)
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


# --- comparison grids (experiments/comparison_study.py) -------------------------------------


def limit_outcome_codes(ds: Any, tau_w_max: float, tau_p_max: float) -> Any:
    """`TUNING_OUTCOMES` codes per scenario: 0 balanced within the torque limits (peak
    |τ_w| ≤ `tau_w_max`, |τ_p| ≤ `tau_p_max`), 1 balanced over a limit, then
    `outcome_codes` + 1 (upright not settled, pendulum overrun, fell, diverged)."""
    over = (ds["peak_abs_tau_w"] > tau_w_max) | (ds["peak_abs_tau_p"] > tau_p_max)
    codes = outcome_codes(ds, tracking=False) + 1
    return codes.where(~(ds["balanced"] & ~over), 0)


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

    Each panel's title gives its balanced and balanced-within-limits fractions.
    """
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    rows = list(panels)
    columns = list(dict.fromkeys(c for r in rows for c in panels[r]))
    fig, axes = plt.subplots(
        len(rows),
        len(columns),
        figsize=(panel_size[0] * len(columns) + 0.8, panel_size[1] * len(rows) + 1.0),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    cmap = ListedColormap(TUNING_COLORS)
    norm = BoundaryNorm(np.arange(-0.5, len(TUNING_OUTCOMES)), cmap.N)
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
            codes = limit_outcome_codes(ds, tau_w_max, tau_p_max)
            field = (ds[x].values, ds[y].values, codes.transpose(y, x).values)
            ax.pcolormesh(*field, cmap=cmap, norm=norm, shading="nearest")
            balanced = float(ds["balanced"].mean())
            within = float((codes == 0).mean())
            ax.text(
                0.5,
                1.02,
                f"{balanced:.0%} balanced, {within:.0%} within limits",
                transform=ax.transAxes,
                ha="center",
                va="bottom",
                fontsize=7,
            )
            labels = labels or (_axis_label(ds, x), _axis_label(ds, y))
    for i, row in enumerate(rows):
        axes[i, 0].set_ylabel(f"{row}\n{labels[1] if labels else ''}", fontsize=8)
    for j in range(len(columns)):
        axes[-1, j].set_xlabel(labels[0] if labels else "", fontsize=8)
    handles = [
        Patch(facecolor=c, edgecolor="0.5", label=n)
        for c, n in zip(TUNING_COLORS, TUNING_OUTCOMES, strict=True)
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
    bottom = (0.45 if ncol == len(handles) else 0.65) / height
    fig.tight_layout(rect=(0, bottom, 1, top))
    if path is not None:
        save_figure(fig, path, dpi=110)
    return fig
