"""HSMC, QSMC and LQR with the paper's (default) and tuned gains on an ideal and a real chair.

    python experiments/comparison_study.py            # the full study (minutes, 2 cores)
    python experiments/comparison_study.py --quick --out /tmp/comparison   # a smoke run

Four controllers, each on its default model: `hsmc` and `lqr_cm` drive the conventional
chair, `qsmc` and `lqr_pm` the chair with the pendulum. Two gain sets each: the paper's
(LQR: the library's defaults) and tuned ones, read from
`experiments/results/{controller}_tuned_gains.json` (SPEC's gains-file format) where that
file exists; a controller without one is reported as "not tuned" (no gains are made up).
Five conditions:

- `ideal`: the paper's chair (unlimited, instant torque, perfect, immediate feedback);
  "balanced within limits" counts the balanced runs whose peak torques stay within
  |τ_w| ≤ 150 N·m, |τ_p| ≤ 50 N·m; "tracking" the balanced runs that also end at the
  commanded speed (SPEC);
- `saturated`: those limits as real saturation of the commanded torques;
- `noisy`: the `noisy` variant's Gaussian measurement noise (seed 0);
- `delayed`: the `delayed` variant: 200 Hz control reading a measurement one period old;
- `all`: the three together.

Every run is one scenario of a grid θ_b0 ∈ [−0.6, 0.6] rad × Δm_b ∈ [−30, 40] kg at
ω_d = 10 rad/s, T = 20 s (float64, RK4 at dt = 1 ms), through `jaxchair.run_sweep`. The
gains are count-1 sweep axes rather than constants, so the paper's and the tuned gains of
a controller share one compiled rollout per condition (JAX's persistent compilation
cache, as the `jaxchair` commands use it). Writes `table.md`, `table.json`, `study.json`,
`maps.png` (every controller × gains × condition) and `maps_{condition}.png` to `--out`
(default `experiments/results/comparison/`).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run from a checkout without installing

from jaxchair.plotting import plot_outcome_grid  # noqa: E402
from jaxchair.runtime import enable_compilation_cache, use_cpu_cores  # noqa: E402
from jaxchair.studies.variants import VARIANTS  # noqa: E402

CONTROLLERS = ("hsmc", "qsmc", "lqr_cm", "lqr_pm")
TITLES = {"hsmc": "CM + HSMC", "qsmc": "PM + QSMC", "lqr_cm": "CM + LQR", "lqr_pm": "PM + LQR"}
LIMITS = {"tau_w_max": 150.0, "tau_p_max": 50.0}
_NOISY, _DELAYED = VARIANTS["noisy"], VARIANTS["delayed"]
_DELAY = {
    "control_every": _DELAYED.config.control_every,
    "delay_periods": _DELAYED.config.delay_periods,
}
CONDITIONS: dict[str, dict[str, Any]] = {
    "ideal": {"description": "the paper's ideal chair", "fixed": {}},
    "saturated": {
        "description": f"torque saturation |τ_w| ≤ {LIMITS['tau_w_max']:g} N·m, "
        f"|τ_p| ≤ {LIMITS['tau_p_max']:g} N·m",
        "fixed": LIMITS,
    },
    "noisy": {
        "description": f"the `noisy` variant: {_NOISY.description}",
        "fixed": _NOISY.realism.magnitudes,
        "noise_seed": _NOISY.realism.noise_seed,
    },
    "delayed": {"description": f"the `delayed` variant: {_DELAYED.description}", **_DELAY},
    "all": {
        "description": "saturated + noisy + delayed together",
        "fixed": {**LIMITS, **_NOISY.realism.magnitudes},
        "noise_seed": _NOISY.realism.noise_seed,
        **_DELAY,
    },
}
SCENARIO_GRID = {"theta_b0": (-0.6, 0.6), "delta_m_b": (-30.0, 40.0)}
OMEGA_D = 10.0
ONE_DEVICE = ("lqr_cm", "lqr_pm")
"""Controllers swept on one host device. LQR's Riccati solve used to call LAPACK's batched
SVD (`jnp.linalg.lstsq`, `pinv`), which jaxlib spreads over the CPU thread pool; with two
host devices on two cores this study's run once hung there (`lapack_dgesdd_ffi` in
`ParallelBatchMap`). The library now solves those least-squares problems by LU instead
(no SVD left; three 2-device LQR sweeps ran clean since), but the results below were made
on one device, and it stays so for reproducibility."""
FULL_GRID, QUICK_GRID = (25, 29), (3, 3)
FULL_T, QUICK_T = 20.0, 4.0
TUNED_FILE = "{controller}_tuned_gains.json"
# How the tuned LQR gains in experiments/results/ were made (one core: with two host
# devices this run once hung in a sharded execute). The SMC ones come from separate
# `jaxchair tune` runs; where `{controller}_tune/job.json` sits beside the file, its job
# is copied into study.json.
TUNE_COMMANDS = {
    name: f"python -m jaxchair tune --controller {name} --steps 15 --batch 16 --validation 64 "
    f"--lr 0.1 --heldout 41x36 --baseline none --host-devices 1 --out /tmp/{name}_tune"
    for name in ("lqr_cm", "lqr_pm")
}
COLUMNS = {
    "controller": "controller",
    "gains": "gains",
    "condition": "condition",
    "balanced": "balanced %",
    "tracking": "tracking %",
    "balanced_within_limits": "balanced within limits %",
    "fell": "fell %",
    "pendulum_overrun": "pendulum overrun %",
    "median_peak_abs_tau_w": "median peak \\|τ_w\\| (N·m)",
    "median_energy": "median energy (J)",
    "saturated_fraction": "saturated, mean (%)",
}
"""Table columns (`table.json` keys -> `table.md` headers). Peak torque, energy and the
saturated fraction are over the balanced runs only; energy is ∫(|P_w| + |P_p|) dt."""


def gains_label(controller: str, gain_set: str) -> str:
    """'paper' for the sliding-mode controllers' paper gains, 'default' for LQR's."""
    if gain_set == "paper" and controller.startswith("lqr"):
        return "default"
    return gain_set


def load_tuned(controller: str, gains_dir: Path) -> tuple[dict[str, float] | None, dict]:
    """The tuned gains of `controller` from `gains_dir` (None if its file is missing)."""
    import jaxchair as jc

    path = gains_dir / TUNED_FILE.format(controller=controller)
    if not path.exists():
        return None, {"file": str(path), "status": "not tuned (no file)"}
    gains = jc.io.gains_to_dict(jc.load_gains(path, jc.get_controller(controller)))
    info = {
        "file": str(path),
        "status": "tuned",
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "gains": gains,
    }
    if controller in TUNE_COMMANDS:
        info["made_by"] = TUNE_COMMANDS[controller] + f"; then cp /tmp/{controller}_tune/gains.json"
    job = gains_dir / f"{controller}_tune" / "job.json"
    if job.exists():
        info["tune_job"] = json.loads(job.read_text(encoding="utf-8"))
    return gains, info


def condition_spec(
    controller: str, gains: dict[str, float], condition: str, grid: tuple[int, int], T: float
) -> Any:
    """The sweep of one controller, gain set and condition. Gains are count-1 axes: data
    of the compiled rollout, not constants in it, so gain sets share a compilation."""
    import jaxchair as jc

    cond = CONDITIONS[condition]
    axes = tuple(
        jc.GridAxis(name, lo, hi, count)
        for (name, (lo, hi)), count in zip(SCENARIO_GRID.items(), grid, strict=True)
    )
    axes += tuple(jc.GridAxis(name, value, value, 1) for name, value in gains.items())
    return jc.SweepSpec(
        controllers=(controller,),
        grid=axes,
        fixed={"omega_d": OMEGA_D},
        config=jc.SimConfig(
            T=T,
            control_every=cond.get("control_every", 1),
            delay_periods=cond.get("delay_periods", 0),
        ),
        realism=jc.Realism(**cond.get("fixed", {}), noise_seed=cond.get("noise_seed", 0)),
    )


def scenario_map(ds: Any) -> Any:
    """The dataset over θ_b0 × Δm_b alone (the count-1 gain axes dropped)."""
    extra = [d for d in ds["balanced"].dims if d not in ("controller", *SCENARIO_GRID)]
    return ds.isel(dict.fromkeys(extra, 0), drop=True)


def row_metrics(ds: Any, condition: str) -> dict[str, Any]:
    """One row of the table from a one-controller sweep (fractions, not percentages)."""
    import numpy as np

    import jaxchair as jc
    from jaxchair.studies.tune import heldout_fraction

    ds = ds.isel(controller=0)
    balanced = np.asarray(ds["balanced"]).astype(bool)
    counts = heldout_fraction(ds, jc.TuneObjective(**LIMITS))
    pendulum = jc.control.DEFAULT_MODEL[str(ds["controller"].values)] == "pendulum"

    def median(values: Any) -> float | None:
        kept = np.asarray(values)[balanced]
        return float(np.median(kept)) if kept.size else None

    saturated = None
    if "tau_w_max" in CONDITIONS[condition].get("fixed", {}) and balanced.any():
        saturated = float(np.asarray(ds["saturated_fraction"])[balanced].mean())
    return {
        "n": counts["n"],
        "balanced": counts["balanced"],
        "tracking": float(np.asarray(ds["tracking"]).mean()),
        "balanced_within_limits": counts["balanced_within_limits"],
        "fell": counts["fell"],
        "pendulum_overrun": float(np.asarray(ds["pendulum_overrun"]).mean()) if pendulum else None,
        "median_peak_abs_tau_w": median(ds["peak_abs_tau_w"]),
        "median_energy": median(ds["energy_w"] + ds["energy_p"]),
        "saturated_fraction": saturated,
    }


def _cell(key: str, value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, str):
        return value
    if key in ("balanced", "tracking", "balanced_within_limits", "fell", "pendulum_overrun"):
        return f"{100 * value:.1f}"
    if key == "saturated_fraction":
        return f"{100 * value:.2f}"
    return f"{value:.4g}"


def table_markdown(rows: list[dict[str, Any]], conditions: list[str]) -> str:
    """The full table (one row per controller × gains × condition) and a compact pivot."""
    lines = ["| " + " | ".join(COLUMNS.values()) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        if row["status"] != "ok":
            cells = [row["controller"], row["gains"], row["condition"], row["status"]]
            cells += ["–"] * (len(COLUMNS) - len(cells))
        else:
            cells = [_cell(k, row[k]) for k in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    pivot = [
        "Balanced % / tracking % (balanced within limits %) per condition:",
        "",
        "| controller | gains | " + " | ".join(conditions) + " |",
        "|---|---|" + "---|" * len(conditions),
    ]
    keys = list(dict.fromkeys((r["controller"], r["gains"]) for r in rows))
    for controller, gains in keys:
        cells = []
        for condition in conditions:
            row = next(
                r
                for r in rows
                if (r["controller"], r["gains"], r["condition"]) == (controller, gains, condition)
            )
            if row["status"] != "ok":
                cells.append(row["status"])
            else:
                cells.append(
                    f"{100 * row['balanced']:.1f} / {100 * row['tracking']:.1f} "
                    f"({100 * row['balanced_within_limits']:.1f})"
                )
        pivot.append(f"| {controller} | {gains} | " + " | ".join(cells) + " |")
    return "\n".join(pivot) + "\n\n" + "\n".join(lines) + "\n"


def write_maps(
    maps: dict[tuple[str, str, str], Any],
    controllers: list[str],
    conditions: list[str],
    out: Path,
    grid_text: str,
) -> list[str]:
    """`maps.png` (rows controller × gains, columns conditions) and one `maps_{condition}.png`
    per condition (rows gain sets, columns controllers); returns the file names."""
    import matplotlib.pyplot as plt  # here: only drawing needs it (and it closes the figures)

    def draw(panels: dict[str, dict[str, Any]], name: str, title: str) -> str:
        fig = plot_outcome_grid(
            panels,
            LIMITS["tau_w_max"],
            LIMITS["tau_p_max"],
            path=out / name,
            title=title,
            missing="not tuned",
            axis_labels=("initial pitch θ_b0 (rad)", "Δm_b (kg)"),
        )
        plt.close(fig)
        return name

    sets = ("paper", "tuned")
    overview = {
        f"{TITLES[c]}, {gains_label(c, g)}": {k: maps[k, c, g] for k in conditions}
        for c in controllers
        for g in sets
    }
    names = [draw(overview, "maps.png", f"Outcome by controller, gains and condition\n{grid_text}")]
    for k in conditions:
        panels = {
            {"paper": "paper / default", "tuned": "tuned"}[g]: {
                TITLES[c]: maps[k, c, g] for c in controllers
            }
            for g in sets
        }
        title = f"{k}: {CONDITIONS[k]['description']}\n{grid_text}"
        names.append(draw(panels, f"maps_{k}.png", title))
    return names


def _git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(HERE.parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _parse_grid(text: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NxM, got {text!r}") from None
    if a < 2 or b < 2:
        raise argparse.ArgumentTypeError(f"need at least 2x2, got {text!r}")
    return a, b


def _parse_names(choices: tuple[str, ...]):
    def parse(text: str) -> list[str]:
        names = [n.strip() for n in text.split(",") if n.strip()]
        unknown = [n for n in names if n not in choices]
        if unknown or not names:
            raise argparse.ArgumentTypeError(f"unknown {unknown}; choose from {list(choices)}")
        return names

    return parse


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke run: grid {QUICK_GRID[0]}x{QUICK_GRID[1]}, T = {QUICK_T} s",
    )
    parser.add_argument("--out", type=Path, default=HERE / "results" / "comparison")
    parser.add_argument(
        "--grid",
        type=_parse_grid,
        default=None,
        help=f"θ_b0 × Δm_b points (default {FULL_GRID[0]}x{FULL_GRID[1]})",
    )
    parser.add_argument("--T", type=float, default=None, help=f"horizon (s, default {FULL_T:g})")
    parser.add_argument("--controllers", type=_parse_names(CONTROLLERS), default=list(CONTROLLERS))
    parser.add_argument(
        "--conditions", type=_parse_names(tuple(CONDITIONS)), default=list(CONDITIONS)
    )
    parser.add_argument(
        "--gains-dir",
        type=Path,
        default=HERE / "results",
        help="folder of {controller}_tuned_gains.json files",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    grid = args.grid or (QUICK_GRID if args.quick else FULL_GRID)
    T = args.T if args.T is not None else (QUICK_T if args.quick else FULL_T)

    use_cpu_cores(None)  # before JAX's backend starts: one host device per core
    import jax

    jax.config.update("jax_enable_x64", True)
    cache = enable_compilation_cache()
    import numpy as np

    import jaxchair as jc

    started = time.perf_counter()
    load_start = os.getloadavg()
    gain_sets: dict[str, dict[str, dict[str, float] | None]] = {}
    tuned_info = {}
    for controller in args.controllers:
        tuned, tuned_info[controller] = load_tuned(controller, args.gains_dir)
        paper = jc.io.gains_to_dict(jc.get_controller(controller).default_gains)
        gain_sets[controller] = {"paper": paper, "tuned": tuned}

    rows: list[dict[str, Any]] = []
    timings: list[dict[str, Any]] = []
    maps: dict[tuple[str, str, str], Any] = {}  # (condition, controller, gain set) -> map
    for condition in args.conditions:
        for controller in args.controllers:
            for gain_set, gains in gain_sets[controller].items():
                label = gains_label(controller, gain_set)
                key = {"controller": controller, "gains": label, "condition": condition}
                maps[condition, controller, gain_set] = None
                if gains is None:
                    rows.append({**key, "status": "not tuned"})
                    continue
                spec = condition_spec(controller, gains, condition, grid, T)
                t0 = time.perf_counter()
                devices = jax.local_devices()[:1] if controller in ONE_DEVICE else None
                ds = scenario_map(jc.run_sweep(spec, progress=False, devices=devices))
                wall = time.perf_counter() - t0
                rows.append({**key, "status": "ok", **row_metrics(ds, condition)})
                maps[condition, controller, gain_set] = ds
                timings.append(
                    {
                        **key,
                        "wall_seconds": wall,
                        "compile_seconds": float(ds.attrs["compile_seconds"]),
                        "compute_seconds": float(ds.attrs["compute_seconds"]),
                        "devices": ds.attrs["devices"],
                    }
                )
                print(
                    f"{condition:9s} {controller:6s} {label:7s} balanced "
                    f"{100 * rows[-1]['balanced']:5.1f} %  ({wall:.1f} s)",
                    file=sys.stderr,
                    flush=True,
                )
    compute_wall = time.perf_counter() - started

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    grid_text = (
        f"θ_b0 ∈ [{SCENARIO_GRID['theta_b0'][0]:g}, {SCENARIO_GRID['theta_b0'][1]:g}] rad × "
        f"Δm_b ∈ [{SCENARIO_GRID['delta_m_b'][0]:g}, {SCENARIO_GRID['delta_m_b'][1]:g}] kg, "
        f"{grid[0]} × {grid[1]}, ω_d = {OMEGA_D:g} rad/s, T = {T:g} s"
    )
    figures = write_maps(maps, args.controllers, args.conditions, out, grid_text)

    table = {"columns": COLUMNS, "rows": rows}
    (out / "table.json").write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    header = (
        f"# Comparison study: HSMC, QSMC and LQR\n\n{grid_text}; float64, RK4 at dt = 1 ms. "
        "Percentages are of all runs of the grid; peak torque, energy (∫(|P_w| + |P_p|) dt) "
        "and the saturated fraction (control instants with a command over its limit) are over "
        "the balanced runs. Balanced within limits: balanced with peak |τ_w| ≤ "
        f"{LIMITS['tau_w_max']:g} N·m and |τ_p| ≤ {LIMITS['tau_p_max']:g} N·m.\n\n"
    )
    (out / "table.md").write_text(header + table_markdown(rows, args.conditions), encoding="utf-8")
    wall = time.perf_counter() - started
    study = {
        "command": " ".join(["python", "experiments/comparison_study.py", *(argv or sys.argv[1:])]),
        "settings": {
            "controllers": {c: jc.control.DEFAULT_MODEL[c] for c in args.controllers},
            "grid": {
                name: {"low": lo, "high": hi, "count": count}
                for (name, (lo, hi)), count in zip(SCENARIO_GRID.items(), grid, strict=True)
            },
            "omega_d": OMEGA_D,
            "T": T,
            "dt": 1e-3,
            "precision": "float64",
            "limits": LIMITS,
            "conditions": CONDITIONS,
            "gains": gain_sets,
            "tuned": tuned_info,
        },
        "timings": {
            "wall_seconds": wall,
            "sweeps_wall_seconds": compute_wall,
            "compile_seconds": float(sum(t["compile_seconds"] for t in timings)),
            "compute_seconds": float(sum(t["compute_seconds"] for t in timings)),
            "sweeps": timings,
        },
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "devices": [str(d) for d in jax.devices()],
            "load_average_start": load_start,
            "load_average_end": os.getloadavg(),
            "compilation_cache": cache,
        },
        "versions": {
            "jaxchair": jc.__version__,
            "jax": jax.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
            "git_commit": _git_commit(),
        },
        "files": ["table.md", "table.json", "study.json", *figures],
    }
    (out / "study.json").write_text(
        json.dumps(study, indent=2, default=_jsonable) + "\n", encoding="utf-8"
    )
    print(f"wrote {', '.join(study['files'])} in {out}/ ({wall:.0f} s)")
    return 0


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON: {value!r}")


if __name__ == "__main__":
    sys.exit(main())
