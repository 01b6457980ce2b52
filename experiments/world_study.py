"""The chair in the real world: ramps, a rider's lean and pushes (SPEC, "Beyond the paper").

    python experiments/world_study.py                 # the full study (minutes, 2 cores)
    python experiments/world_study.py --quick --out /tmp/world   # a smoke run

Four controllers on their default models (`hsmc`, `lqr_cm`: the conventional chair;
`qsmc`, `lqr_pm`: the chair with the pendulum), each with every gain set it has: the
paper's (LQR: the library's defaults), `tuned` (tuned on flat ground,
`experiments/results/{controller}_tuned_gains.json`) and `ramp` (tuned over ramps,
`experiments/results/{controller}_ramp_gains.json`); a missing file is reported, never
made up. Two conditions: the paper's ideal chair, and torque saturation at 150 / 50 N·m.
Every scenario starts upright (θ_b0 = 0) at ω_d = 4 rad/s (about 1 m/s); the controllers
believe the paper's flat model (slope, lean and push are the plant's alone).

Every "holds", "recovers" and "survives" here is SPEC's `tracking`: balanced at T *and*
at the commanded speed, |θ̇_w − ω_d| ≤ 0.1 |ω_d| + 0.5 rad/s. Upright alone is not safe:
a chair that stays up by racing off (or by rolling back down a ramp) has not done its job.

- **ramp map**: slope ∈ [−0.1, 0.1] rad × Δm_b ∈ [−30, 40] kg, T = 20 s: where the chair
  holds the ramp (`tracking`), where it is only balanced, and for the runs that hold it
  uphill at Δm_b = 0, +20, +40 kg the wheel energy per metre climbed,
  ∫|P_w| dt / (r θ_w(T) sin α). The 1:12 question is asked at exactly ±1/12 with
  Δm_b = 0, +20, +40 kg.
- **push recovery**: `find_boundary(verdict="tracking")` along the push force (0 to
  4000 N, forward, at t = 1 s) for durations 0.2, 0.6 and 1 s and Δm_b from −30 to 40 kg,
  T = 10 s: the largest push after which the chair still tracks at T, as force and impulse.
- **lean**: the rider's lean from −0.3 to 0.3 rad (0.005 apart) for Δm_b from −30 to
  40 kg, T = 20 s: the leans around upright at which each controller keeps the chair up
  *and at speed* (not fallen, settled |θ̇_b(T)| < 0.05 rad/s, and SPEC's speed band, at
  any pitch: a conventional chair under a leaning rider can only settle at θ_b ≈ −δ, so
  `balanced`, and with it `tracking`, is the ±0.02 rad band by definition), those it ends
  `tracking` and `balanced` in, and those it merely stays up in at any speed.

Writes `study.json` (every number), `tables.md`, `ramp_maps.png` and `lean.png` to `--out`
(default `experiments/results/world/`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run from a checkout without installing

from jaxchair.runtime import enable_compilation_cache, use_cpu_cores  # noqa: E402

CONTROLLERS = ("hsmc", "qsmc", "lqr_cm", "lqr_pm")
TITLES = {"hsmc": "CM + HSMC", "qsmc": "PM + QSMC", "lqr_cm": "CM + LQR", "lqr_pm": "PM + LQR"}
GAIN_FILES = {
    "tuned": "{c}_tuned_gains.json",
    "ramp": "{c}_ramp_gains.json",
    "ramp_cmaes": "{c}_ramp_cmaes_gains.json",
}
LIMITS = {"tau_w_max": 150.0, "tau_p_max": 50.0}
CONDITIONS = {"ideal": {}, "saturated": LIMITS}
OMEGA_D, RADIUS = 4.0, 0.26
RAMP_1_12 = 1.0 / 12.0
# Slope counts 4k + 1 put ±1/12 on the grid (spacing 0.2 / (4k)); 15 masses: 5 kg apart.
FULL = {"slopes": 25, "masses": 15, "lean_masses": 8, "pushes": 17, "leans": 121, "T": 20.0}
QUICK = {"slopes": 5, "masses": 3, "lean_masses": 2, "pushes": 3, "leans": 5, "T": 2.0}
PUSH_DURATIONS, PUSH_MASSES, PUSH_START, PUSH_T = (0.2, 0.6, 1.0), (-30.0, 40.0, 8), 1.0, 10.0


def gain_sets(controller: str) -> tuple[dict[str, dict[str, float]], dict[str, str]]:
    """name -> gains of every gain set `controller` has, and the status of each file."""
    import jaxchair as jc

    ctrl = jc.get_controller(controller)
    sets = {"paper": jc.io.gains_to_dict(ctrl.default_gains)}
    status = {}
    for name, pattern in GAIN_FILES.items():
        path = HERE / "results" / pattern.format(c=controller)
        if path.exists():
            sets[name] = jc.io.gains_to_dict(jc.load_gains(path, ctrl))
            status[name] = str(path.relative_to(HERE.parent))
        else:
            status[name] = f"missing ({path.name})"
    return sets, status


def spec(controller: str, gains: dict, condition: str, grid: list, T: float) -> Any:
    """One controller's sweep; gains are count-1 axes so that gain sets share a compile."""
    import jaxchair as jc

    axes = [jc.GridAxis(*g) for g in grid]
    axes += [jc.GridAxis(k, v, v, 1) for k, v in gains.items()]
    return jc.SweepSpec(
        controllers=(controller,),
        grid=tuple(axes),
        fixed={"theta_b0": 0.0, "omega_d": OMEGA_D},
        config=jc.SimConfig(T=T),
        realism=jc.Realism(**CONDITIONS[condition], push_start=PUSH_START),
    )


def squeeze(ds: Any, keep: tuple[str, ...]) -> Any:
    drop = [d for d in ds["balanced"].dims if d not in ("controller", *keep)]
    return ds.isel(dict.fromkeys(drop, 0), drop=True).isel(controller=0)


def ramp(controller: str, gains: dict, condition: str, size: dict) -> dict[str, Any]:
    import numpy as np

    import jaxchair as jc

    grid = [("slope", -0.1, 0.1, size["slopes"]), ("delta_m_b", -30.0, 40.0, size["masses"])]
    s = spec(controller, gains, condition, grid, size["T"])
    ds = squeeze(jc.run_sweep(s, progress=False), ("slope", "delta_m_b"))
    balanced = np.asarray(ds["balanced"].transpose("slope", "delta_m_b")).astype(bool)
    # Balanced in pitch is not enough on a ramp: a chair rolling back down it, or racing
    # up it, is balanced. It holds the ramp where it tracks (SPEC: at the commanded speed).
    holds = np.asarray(ds["tracking"].transpose("slope", "delta_m_b")).astype(bool)
    slopes, masses = np.asarray(ds["slope"]), np.asarray(ds["delta_m_b"])
    per_metre = climb_cost(controller, gains, condition, size, slopes, masses, holds)
    in_box = np.abs(slopes) <= RAMP_1_12 + 1e-9

    def at(slope: float, mass: float) -> bool | None:
        i, j = np.argmin(np.abs(slopes - slope)), np.argmin(np.abs(masses - mass))
        on_grid = abs(slopes[i] - slope) < 1e-9 and abs(masses[j] - mass) < 1e-9
        return bool(holds[i, j]) if on_grid else None

    return {
        "slopes": slopes.tolist(),
        "masses": masses.tolist(),
        "balanced": balanced.astype(int).tolist(),
        "holds": holds.astype(int).tolist(),
        "balanced_fraction": float(balanced.mean()),
        "holds_fraction": float(holds.mean()),
        "balanced_fraction_1_12_box": float(balanced[in_box].mean()),
        "holds_fraction_1_12_box": float(holds[in_box].mean()),
        "energy_per_metre_climbed": per_metre,
        "median_energy_per_metre_climbed": (
            float(np.median(list(per_metre.values()))) if per_metre else None
        ),
        "ramp_1_12": {
            f"{way} dm_b={m:+g}": at(sign * RAMP_1_12, m)
            for way, sign in (("up", 1), ("down", -1))
            for m in (0.0, 20.0, 40.0)
        },
    }


def climb_cost(
    controller: str,
    gains: dict,
    condition: str,
    size: dict,
    slopes: Any,
    masses: Any,
    balanced: Any,
) -> dict[str, float]:
    """Wheel energy per metre climbed, ∫|P_w| dt / (r θ_w(T) sin α), of the tracking runs
    uphill at Δm_b = 0, +20, +40 kg (one run each, for its final wheel angle)."""
    import numpy as np

    import jaxchair as jc
    from jaxchair.studies.runner import run_scenario

    run_gains = jc.get_controller(controller).make_gains(**gains)
    actuators = jc.Actuators(**CONDITIONS[condition]) if CONDITIONS[condition] else None
    out = {}
    for i, slope in enumerate(slopes):
        for j, mass in enumerate(masses):
            if slope <= 0 or not balanced[i, j] or mass not in (0.0, 20.0, 40.0):
                continue
            run = run_scenario(
                controller=controller,
                theta_b0=0.0,
                omega_d=OMEGA_D,
                delta_m_b=float(mass),
                gains=run_gains,
                plant_deltas={"slope": float(slope)},
                config=jc.SimConfig(T=size["T"]),
                actuators=actuators,
                record=False,
            )
            height = RADIUS * float(run.final_state.q[1]) * np.sin(slope)
            if height > 0.05:  # it really climbed
                out[f"slope={slope:.4f} dm_b={mass:+g}"] = run.metrics["energy_w"] / height
    return out


def push(controller: str, gains: dict, condition: str, size: dict) -> dict[str, Any]:
    import numpy as np

    import jaxchair as jc

    top = 4000.0
    grid = [
        ("push_force", 0.0, top, size["pushes"]),
        ("push_duration", min(PUSH_DURATIONS), max(PUSH_DURATIONS), len(PUSH_DURATIONS)),
        ("delta_m_b", *PUSH_MASSES),
    ]
    s = spec(controller, gains, condition, grid, min(PUSH_T, size["T"]))
    keep = ("push_force", "push_duration", "delta_m_b", "transition")
    ds = squeeze(jc.find_boundary(s, "push_force", 5.0, verdict="tracking"), keep)
    out = {}
    for i, duration in enumerate(np.asarray(ds["push_duration"])):
        for j, mass in enumerate(np.asarray(ds["delta_m_b"])):
            line = ds.isel(push_duration=i, delta_m_b=j)
            unpushed = bool(line["tracking"].isel(push_force=0))
            lower, below = np.asarray(line["boundary_lower"]), np.asarray(line["tracking_below"])
            losses = [lo for lo, b in zip(lower, below, strict=True) if b and np.isfinite(lo)]
            if not unpushed:
                force = None  # does not track even without a push
            elif losses:
                force = float(losses[0])  # the last force tracked before the first loss
            else:
                force = top if bool(line["tracking"].isel(push_force=-1)) else None
            out[f"duration={duration:g} dm_b={mass:+g}"] = {
                "tracking_without_push": unpushed,
                "balanced_without_push": bool(line["balanced"].isel(push_force=0)),
                "largest_force_N": force,
                "largest_impulse_Ns": None if force is None else force * float(duration),
                "at_least": force == top,
            }
    return out


def interval(values: Any, ok: Any) -> list[float] | None:
    """The contiguous stretch of `values` around 0 where `ok` holds ([low, high]), or None."""
    import numpy as np

    centre = int(np.argmin(np.abs(values)))
    if not ok[centre]:
        return None
    lo = hi = centre
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    while hi < len(values) - 1 and ok[hi + 1]:
        hi += 1
    return [float(values[lo]), float(values[hi])]


def lean(controller: str, gains: dict, condition: str, size: dict) -> dict[str, Any]:
    """Per Δm_b: the leans around upright at which the chair stays up at speed (not
    fallen, not diverged, settled: |θ̇_b(T)| < 0.05 rad/s, and |θ̇_w − ω_d| within SPEC's
    tracking band, at any pitch), those it ends `tracking` and `balanced` in, and those it
    merely stays up in at any speed. A conventional chair cannot hold θ_b = 0 under a leaning rider (no
    torque on the body but the wheels' reaction): it settles with the rider's CoG over the
    axle, θ_b ≈ −δ, so its balanced interval is the tolerance's ±0.02 by definition."""
    import numpy as np

    import jaxchair as jc

    grid = [
        ("lean", -0.3, 0.3, size["leans"]),
        ("delta_m_b", -30.0, 40.0, size["lean_masses"]),
    ]
    s = spec(controller, gains, condition, grid, size["T"])
    ds = squeeze(jc.run_sweep(s, progress=False), ("lean", "delta_m_b"))
    leans = np.asarray(ds["lean"])
    config = jc.SimConfig()
    out = {}
    for j, mass in enumerate(np.asarray(ds["delta_m_b"])):
        line = ds.isel(delta_m_b=j)
        up = ~np.asarray(line["fell"]) & ~np.asarray(line["diverged"])
        up &= np.abs(np.asarray(line["final_dtheta_b"])) < config.balance_dtheta_b
        band = jc.sim.TRACKING_REL * abs(OMEGA_D) + jc.sim.TRACKING_ABS
        at_speed = up & (np.abs(np.asarray(line["final_speed_error"])) <= band)
        out[f"{mass:+g}"] = {
            "up_at_speed": interval(leans, at_speed),
            "tracks": interval(leans, np.asarray(line["tracking"]).astype(bool)),
            "balanced": interval(leans, np.asarray(line["balanced"]).astype(bool)),
            "stays_up_any_speed": interval(leans, up),
        }
    return out


def ramp_figure(study: dict, path: Path) -> None:
    """Tracking on the ramp map, controllers by row and gain sets by column (ideal chair;
    saturation changes little here, see tables.md)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    controllers = list(study["gains"])
    columns = list(dict.fromkeys(g for c in controllers for g in study["gains"][c]))
    fig, axes = plt.subplots(
        len(controllers),
        len(columns),
        figsize=(3.0 * len(columns), 2.3 * len(controllers)),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    for i, c in enumerate(controllers):
        for j, g in enumerate(columns):
            ax = axes[i, j]
            ax.tick_params(labelsize=7)
            if g not in study["ramp"][c]:
                ax.text(0.5, 0.5, "no such gains", ha="center", va="center", transform=ax.transAxes)
                continue
            r = study["ramp"][c][g]["ideal"]
            s, m = np.asarray(r["slopes"]), np.asarray(r["masses"])
            level = np.asarray(r["balanced"]) + np.asarray(r["holds"])  # 0, 1 or 2
            ax.pcolormesh(s, m, level.T, cmap="RdYlGn", vmin=0, vmax=2, shading="nearest")
            for x in (-RAMP_1_12, RAMP_1_12):
                ax.axvline(x, color="k", lw=0.8, ls="--")
            ax.set_title(f"{TITLES[c]}, {g}: {100 * r['holds_fraction']:.0f} %", fontsize=8)
            if j == 0:
                ax.set_ylabel("Δm_b (kg)", fontsize=8)
            if i == len(controllers) - 1:
                ax.set_xlabel("slope α (rad)", fontsize=8)
    fig.suptitle(
        "Holds the ramp (green: tracking, balanced at the commanded speed; yellow: balanced, "
        "off speed; red: not balanced), T = 20 s, θ_b0 = 0, ω_d = 4 rad/s; dashed: 1:12",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def lean_figure(study: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(study["gains"]), figsize=(3 * len(study["gains"]), 3.2), sharey=True, squeeze=False
    )
    axes = axes[0]
    for ax, c in zip(axes, study["gains"], strict=True):
        for g, style in zip(study["gains"][c], ("-", "--", ":", "-."), strict=False):
            curve = study["lean"][c][g]["ideal"]
            pts = [(float(m), v["up_at_speed"]) for m, v in curve.items() if v["up_at_speed"]]
            if not pts:
                continue
            masses = [p[0] for p in pts]
            (line,) = ax.plot(masses, [p[1][1] for p in pts], style, label=g)
            ax.plot(masses, [p[1][0] for p in pts], style, color=line.get_color())
        ax.set_title(f"{TITLES[c]}: lean it holds speed in", fontsize=9)
        ax.set_xlabel("Δm_b (kg)")
        ax.axhline(0, color="k", lw=0.5)
        ax.legend(fontsize=6)
    axes[0].set_ylabel("lean δ (rad), backward < 0 < forward")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def yes(answer: bool | None) -> str:
    return "–" if answer is None else ("yes" if answer else "no")


def tables(study: dict) -> str:
    lines = ["# World study: ramps, lean, pushes", ""]
    lines += [
        "## Ramp map (holds the ramp: `tracking`, balanced and at the commanded speed at T; "
        "% of the map, of |slope| ≤ 1:12; balanced % of the map) and the 1:12 ramp",
        "",
    ]
    lines += [
        "| controller | gains | condition | holds, map | holds, 1:12 box | balanced, map "
        "| up 1:12, +20 kg | up 1:12, +40 kg "
        "| down 1:12, +20 kg | J/m climbed, 1:20, +0 kg | J/m climbed, 1:12, +20 kg |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in study["gains"]:
        for g in study["gains"][c]:
            for cond in CONDITIONS:
                r = study["ramp"][c][g][cond]
                q, e = r["ramp_1_12"], r["energy_per_metre_climbed"]
                costs = [e.get(k) for k in ("slope=0.0500 dm_b=+0", "slope=0.0833 dm_b=+20")]
                lines.append(
                    f"| {TITLES[c]} | {g} | {cond} | {100 * r['holds_fraction']:.0f} "
                    f"| {100 * r['holds_fraction_1_12_box']:.0f} "
                    f"| {100 * r['balanced_fraction']:.0f} "
                    f"| {yes(q['up dm_b=+20'])} | {yes(q['up dm_b=+40'])} "
                    f"| {yes(q['down dm_b=+20'])} | "
                    + " | ".join("–" if v is None else f"{v:.0f}" for v in costs)
                    + " |"
                )
    lines += [
        "",
        "## Largest push recovered (tracking at T; N, impulse N·s), forward, at t = 1 s",
        "",
    ]
    shown = ("-30", "+0", "+40")  # the table's masses; study.json has every line
    keys = [
        k
        for k in next(iter(next(iter(study["push"].values())).values()))["ideal"]
        if k.endswith(shown)
    ]
    lines += [
        "| controller | gains | condition | "
        + " | ".join(k.replace("duration=", "").replace(" dm_b=", " s, ") + " kg" for k in keys)
        + " |"
    ]
    lines += ["|---|---|---|" + "---|" * len(keys)]
    for c in study["gains"]:
        for g in study["gains"][c]:
            for cond in CONDITIONS:
                p = study["push"][c][g][cond]
                cells = []
                for k in keys:
                    v = p[k]
                    if not v["tracking_without_push"]:
                        cells.append("does not track unpushed")
                    elif v["largest_force_N"] is None:
                        cells.append("–")
                    else:
                        cells.append(
                            f"{'≥' if v['at_least'] else ''}{v['largest_force_N']:.0f} ({v['largest_impulse_Ns']:.0f})"
                        )
                lines.append(f"| {TITLES[c]} | {g} | {cond} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Lean survived: up and at speed at any pitch (rad, [backward, forward]; in "
        "brackets: `tracking` / up at any speed) by Δm_b",
        "",
    ]
    masses = list(next(iter(next(iter(study["lean"].values())).values()))["ideal"])
    lines += [
        "| controller | gains | condition | " + " | ".join(f"{m} kg" for m in masses) + " |",
        "|---|---|---|" + "---|" * len(masses),
    ]

    def span(v: list | None) -> str:
        return "–" if v is None else f"{v[0]:+.3f}…{v[1]:+.3f}"

    for c in study["gains"]:
        for g in study["gains"][c]:
            for cond in CONDITIONS:
                lean_c = study["lean"][c][g][cond]
                cells = [
                    f"{span(lean_c[m]['up_at_speed'])} ({span(lean_c[m]['tracks'])} / "
                    f"{span(lean_c[m]['stays_up_any_speed'])})"
                    for m in masses
                ]
                lines.append(f"| {TITLES[c]} | {g} | {cond} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a tiny smoke run")
    parser.add_argument("--out", type=Path, default=HERE / "results" / "world")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated")
    parser.add_argument(
        "--parts",
        default="ramp,push,lean",
        help="comma-separated parts to compute; the others are kept from --out's study.json",
    )
    parser.add_argument(
        "--redraw",
        action="store_true",
        help="only redraw tables and figures from --out's study.json",
    )
    args = parser.parse_args(argv)
    use_cpu_cores(None)  # before JAX starts: one host device per core
    enable_compilation_cache()
    import jax

    jax.config.update("jax_enable_x64", True)
    if args.redraw:
        study = json.loads((args.out / "study.json").read_text(encoding="utf-8"))
        write_outputs(study, args.out)
        return 0
    size = QUICK if args.quick else FULL
    started = time.perf_counter()
    parts = args.parts.split(",")
    if set(parts) - {"ramp", "push", "lean"}:
        parser.error(f"--parts: each of ramp, push, lean, not {args.parts!r}")
    study: dict[str, Any] = {
        "size": size,
        "omega_d": OMEGA_D,
        "gains": {},
        "gain_files": {},
        "ramp": {},
        "push": {},
        "lean": {},
    }
    if len(parts) < 3:  # the parts not asked for come from the stored study
        stored = json.loads((args.out / "study.json").read_text(encoding="utf-8"))
        if stored["size"] != size:
            parser.error("--parts: the stored study.json was computed at another size")
        study.update({k: v for k, v in stored.items() if k not in parts})
    for c in args.controllers.split(","):
        sets, status = gain_sets(c)
        study["gains"][c], study["gain_files"][c] = sets, status
        chosen = (("ramp", ramp), ("push", push), ("lean", lean))
        for part, fn in (pair for pair in chosen if pair[0] in parts):
            study[part][c] = {
                g: {cond: fn(c, gains, cond, size) for cond in CONDITIONS}
                for g, gains in sets.items()
            }
            print(
                f"world study: {c} {part} ({time.perf_counter() - started:.0f} s)", file=sys.stderr
            )
    study["seconds"] = time.perf_counter() - started
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "study.json").write_text(json.dumps(study, indent=1), encoding="utf-8")
    write_outputs(study, args.out)
    print(f"wrote {args.out} ({study['seconds']:.0f} s)", file=sys.stderr)
    return 0


def write_outputs(study: dict, out: Path) -> None:
    (out / "tables.md").write_text(tables(study), encoding="utf-8")
    ramp_figure(study, out / "ramp_maps.png")
    lean_figure(study, out / "lean.png")


if __name__ == "__main__":
    raise SystemExit(main())
