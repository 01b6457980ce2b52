"""The stability boundary by bisection against the dense grid of the same resolution.

    python experiments/boundary_vs_grid.py            # the full run (a few minutes, 2 cores)
    python experiments/boundary_vs_grid.py --T 2 --lines 13 --out /tmp/b.json   # a smoke run

Conventional chair + HSMC, omega_d = 10 rad/s, T = 20 s: 121 lines theta_b0 in [-0.6, 0.6],
searched along delta_m_b in [-30, 40] kg to tol = 0.1 kg. `find_boundary` scans each line
coarsely (every 2 kg and every 5 kg, one run each) and bisects every bracket; the dense grid
is the 121 x 701 sweep of spacing 0.1 kg, which locates a crossing to the same +-0.05 kg.
Both are timed here, on this machine, one after the other (no compilation cache). Writes
`experiments/results/boundary_vs_grid.json` and `.png` (the dense map, the bisection
boundary of the first coarse spacing overlaid).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run from a checkout without installing

from jaxchair.runtime import use_cpu_cores  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=float, default=20.0, help="horizon (s)")
    parser.add_argument("--lines", type=int, default=121, help="theta_b0 lines in [-0.6, 0.6]")
    parser.add_argument("--tol", type=float, default=0.1, help="bisection tolerance (kg)")
    parser.add_argument(
        "--coarse", type=int, nargs="+", default=[36, 15], help="coarse scan points per line"
    )
    parser.add_argument("--out", type=Path, default=HERE / "results" / "boundary_vs_grid.json")
    args = parser.parse_args(argv)

    use_cpu_cores(None)  # before JAX's backend starts: one host device per core
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxchair as jc
    from jaxchair.studies.boundary import grid_equivalent_points

    lo, hi = -30.0, 40.0

    def spec(count: int) -> jc.SweepSpec:
        return jc.SweepSpec(
            controllers=("hsmc",),
            grid=(
                jc.GridAxis("theta_b0", -0.6, 0.6, args.lines),
                jc.GridAxis("delta_m_b", lo, hi, count),
            ),
            fixed={"omega_d": 10.0},
            config=jc.SimConfig(T=args.T),
        )

    load_start = os.getloadavg()
    boundaries = []
    for count in args.coarse:
        t0 = time.perf_counter()
        ds = jc.find_boundary(spec(count), "delta_m_b", args.tol, progress=True)
        boundaries.append((ds, time.perf_counter() - t0))
    # the grid of spacing tol over the same range: the same +-tol/2 resolution
    n_dense = grid_equivalent_points(jc.GridAxis("delta_m_b", lo, hi, 2), args.tol)
    t0 = time.perf_counter()
    dense = jc.run_sweep(spec(n_dense), progress=True)
    dense_wall = time.perf_counter() - t0
    dense_sims = int(dense["balanced"].size)

    def fine_look(example: dict, points: int = 81) -> dict:
        """`balanced` at 81 points around a disagreement, on its own line: what lies there."""
        a, b = sorted((example["boundary"], example["sweep_boundary"]))
        theta = example["theta_b0"]
        look = jc.SweepSpec(
            controllers=("hsmc",),
            grid=(
                jc.GridAxis("theta_b0", theta, theta, 1),
                jc.GridAxis("delta_m_b", a - 0.1, b + 0.1, points),
            ),
            fixed={"omega_d": 10.0},
            config=jc.SimConfig(T=args.T),
        )
        inside = jc.run_sweep(look, progress=False)["balanced"].values.ravel()
        return {
            **example,
            "delta_m_b_range": [a - 0.1, b + 0.1],
            "balanced_pattern": "".join("#" if v else "." for v in inside),
        }

    rows = []
    for ds, wall in boundaries:
        a = ds.attrs
        counts = ds["n_transitions"].sel(controller="hsmc").values
        rows.append(
            {
                "coarse_points_per_line": int(ds.sizes["delta_m_b"]),
                "coarse_spacing_kg": a["coarse_spacing"],
                "bisection_iterations": int(a["bisection_iterations"]),
                "simulations": {
                    "coarse": int(a["n_simulations_coarse"]),
                    "bisection": int(a["n_simulations_bisection"]),
                    "total": int(a["n_simulations"]),
                },
                "seconds": {
                    "wall": wall,
                    "compute": a["compute_seconds"],
                    "compile": a["compile_seconds"],
                },
                "saving_vs_dense": {
                    "simulations": dense_sims / int(a["n_simulations"]),
                    "wall": dense_wall / wall,
                    "compute": dense.attrs["compute_seconds"] / a["compute_seconds"],
                },
                "transitions_per_line": {
                    str(k): int((counts == k).sum()) for k in sorted(set(counts.tolist()))
                },
                "lines_may_have_missed": int(ds["may_have_missed"].sum()),
                "agreement_with_dense": jc.studies.boundary.compare_to_sweep(ds, dense, "hsmc"),
            }
        )
        examples = rows[-1]["agreement_with_dense"]["examples"]["over_resolution"]
        rows[-1]["fine_look_at_differences"] = [fine_look(e) for e in examples[:3]]
    load = os.getloadavg()
    result = {
        "schema": "jaxchair-boundary-vs-grid/1",
        "command": "python experiments/boundary_vs_grid.py " + " ".join(argv or sys.argv[1:]),
        "setup": {
            "model": "conventional",
            "controller": "hsmc",
            "omega_d": 10.0,
            "T": args.T,
            "dt": 1e-3,
            "precision": "float64",
            "lines": {"theta_b0": [-0.6, 0.6, args.lines]},
            "search": {"delta_m_b": [lo, hi]},
            "tol_kg": args.tol,
            "resolution": "bisection midpoint and dense-grid midpoint both within tol/2",
        },
        "dense_grid": {
            "points": [args.lines, n_dense],
            "spacing_kg": (hi - lo) / (n_dense - 1),
            "simulations": dense_sims,
            "seconds": {
                "wall": dense_wall,
                "compute": dense.attrs["compute_seconds"],
                "compile": dense.attrs["compile_seconds"],
            },
        },
        "bisection": rows,
        "machine": {
            "cpu_count": os.cpu_count(),
            "jax_devices": f"{len(jax.devices())} x {jax.devices()[0].platform}",
            "jax": jax.__version__,
            "load_average_start": list(load_start),
            "load_average_end": list(load),
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    png = args.out.with_suffix(".png")
    import matplotlib.pyplot as plt

    fig = jc.plotting.plot_boundary_map(boundaries[0][0], dense, path=png)
    plt.close(fig)
    print(json.dumps({k: result[k] for k in ("dense_grid", "bisection")}, indent=2))
    print(f"wrote {args.out} and {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
