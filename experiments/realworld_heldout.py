"""Issue 25's held-out test: controllers on fresh scenarios of the real-world box.

The box (issue 25): θ_b0 ~ U(−0.3, 0.3) rad, Δm_b ~ U(−30, 40) kg, slope ~ U(−0.083, 0.083)
rad, ω_d ~ U(0, 8) rad/s; one push U(−300, 300) N at 5 s for 0.2 s; torque clipped at
150 / 50 N·m, motor lag 10 ms; noise θ_b 0.002 rad, θ̇_b 0.02 rad/s; a delay of 5 control
periods; dt 1 ms, T 20 s; the exact law. Besides SPEC's verdicts it reports the wheel
energy ∫|P_w| dt per metre travelled on the runs that track (the paper's power claim),
from the final wheel angle (the sweep's dataset does not hold the distance).

    PYTHONPATH=$PWD python experiments/realworld_heldout.py GAINS_OR_NAME ... \
        [--samples 1024] [--seed 1] [--out experiments/results/realworld_heldout.json]

Each argument is a gains or policy file (it names its controller) or a controller name
(its default gains). Training boxes use seed 0 (`jaxchair tune`'s batches and validation
come from `PRNGKey(0)` folds), so seed 1 here is fresh scenarios.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

import jaxchair as jc
from jaxchair.io import read_gains_file
from jaxchair.physics import TABLE_2
from jaxchair.sim import SimConfig
from jaxchair.studies.tune import ScenarioBox, realism_table, sample_box, scenarios_from_inputs

REALISM = {
    "tau_w_max": 150.0,
    "tau_p_max": 50.0,
    "motor_lag": 0.01,
    "noise_theta_b": 0.002,
    "noise_dtheta_b": 0.02,
    "push_force": (-300.0, 300.0),
    "push_start": 5.0,
    "push_duration": 0.2,
}


def real_world_box(noise_seed: int) -> ScenarioBox:
    """Issue 25's box, its noise drawn from `noise_seed`."""
    realism, ranges = realism_table({**REALISM, "noise_seed": noise_seed})
    return ScenarioBox(
        theta_b0=(-0.3, 0.3),
        delta_m_b=(-30.0, 40.0),
        omega_d=(0.0, 8.0),
        params={"slope": (-0.083, 0.083)},
        realism=realism,
        realism_ranges=ranges,
    )


def controller_and_gains(item: str):
    if Path(item).is_file():
        return read_gains_file(item)
    controller = jc.get_controller(item)
    return controller, controller.default_gains


def evaluate(item: str, samples: int, seed: int, T: float) -> dict:
    controller, gains = controller_and_gains(item)
    model = jc.get_model(controller.model)
    config = SimConfig(T=T, delay_periods=5)
    box = real_world_box(noise_seed=seed)
    inputs = sample_box(jax.random.PRNGKey(seed), box, samples, np.float64)
    scenarios = scenarios_from_inputs(model, inputs, TABLE_2, np.float64, box.realism)

    @jax.jit
    def run(g, sc):
        def one(s):
            out = jc.simulate(model, controller, s, g, config, record=False)
            return out.metrics, out.final_state.q[1] - s.initial.q[1]

        return jax.vmap(one)(sc)

    started = time.perf_counter()
    metrics, wheel_angle = jax.block_until_ready(run(gains, scenarios))
    seconds = time.perf_counter() - started
    tracking = np.asarray(metrics.tracking)
    distance = np.abs(np.asarray(wheel_angle)) * TABLE_2.r  # m
    energy = np.asarray(metrics.energy_w)
    moving = tracking & (distance > 1.0)  # ω_d ≈ 0 runs travel nothing: no per-metre figure
    return {
        "source": item,
        "controller": controller.name,
        "samples": samples,
        "seed": seed,
        "balanced": float(np.mean(metrics.balanced)),
        "tracking": float(np.mean(tracking)),
        "fell": float(np.mean(metrics.fell)),
        "wheel_energy_per_metre_J": float(energy[moving].sum() / distance[moving].sum()),
        "median_wheel_energy_per_metre_J": float(np.median(energy[moving] / distance[moving])),
        "runs_per_metre_figure": int(moving.sum()),
        "seconds_with_compile": round(seconds, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("items", nargs="+", help="gains/policy files or controller names")
    parser.add_argument("--samples", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--T", type=float, default=20.0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)
    rows = [evaluate(item, args.samples, args.seed, args.T) for item in args.items]
    for row in rows:
        print(json.dumps(row))
    if args.out is not None:
        args.out.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
