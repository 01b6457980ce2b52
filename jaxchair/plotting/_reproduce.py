"""The reproduction's pictures: the counterparts of the paper's Figures 2–21 and an overview.

They go to files only, so they are bare `Figure`s: drawing them loads no pyplot and leaves
the caller's figures and backend alone. Line styles differ as well as colours, so the
figures read in greyscale.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxchair.plotting._style import new_figure, save_figure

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


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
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
        fig = new_figure((6.4, 3.6), shown=False)
        ax = fig.subplots()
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
    fig = new_figure((5.5 * len(cases), 9), shown=False)
    axes = fig.subplots(len(rows), len(cases), squeeze=False, sharex="col")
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
