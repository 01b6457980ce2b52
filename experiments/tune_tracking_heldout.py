"""Held-out `tracking` of the committed tuning runs, which predate the verdict.

Sweeps the paper's, the tuned and the CMA-ES gains of `experiments/results/{hsmc,qsmc}_tune`
on their held-out grid again (121 x 71 over θ_b0 ∈ [−0.6, 0.6] rad × Δm_b ∈ [−30, 40] kg,
ω_d = 10 rad/s, T = 20 s, exact law, no realism) and judges each run by `balanced` and by
`tracking`, within the tune's limits (|τ_w| ≤ 150 N·m, |τ_p| ≤ 50 N·m) and at any torque.
Checks that the balanced fractions equal the committed ones, bit for bit, then writes
`experiments/results/tune_tracking_heldout.json` (docs/tuning.md's results table).

    python experiments/tune_tracking_heldout.py
"""

from __future__ import annotations

import json
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
OUT = RESULTS / "tune_tracking_heldout.json"


def main() -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxchair as jc
    from jaxchair.runtime import enable_compilation_cache
    from jaxchair.studies.sweep import run_sweep
    from jaxchair.studies.tune import TuneObjective, heldout_fraction

    enable_compilation_cache()
    table: dict[str, dict[str, dict]] = {}
    for controller in ("hsmc", "qsmc"):
        summary = json.loads((RESULTS / f"{controller}_tune" / "summary.json").read_text())
        for label, method in summary["methods"].items():
            spec = jc.SweepSpec(
                controllers=(controller,),
                grid=(
                    jc.GridAxis("theta_b0", -0.6, 0.6, 121),
                    jc.GridAxis("delta_m_b", -30.0, 40.0, 71),
                ),
                fixed={"omega_d": 10.0},
                gains={controller: method["gains"]},
                config=jc.SimConfig(T=20.0),
            )
            fractions = heldout_fraction(run_sweep(spec, progress=False), TuneObjective())
            for key, value in method["heldout"].items():
                assert fractions[key] == value, (controller, label, key, fractions[key], value)
            table.setdefault(controller, {})[label] = fractions
            print(controller, label, json.dumps(fractions), flush=True)
    OUT.write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
