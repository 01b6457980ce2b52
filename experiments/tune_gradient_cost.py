"""What one gradient of the tuning objective costs: time and peak memory.

Measures `jax.value_and_grad` of the QSMC objective (the library's `batch_value_and_grad`,
per-scenario gradients) for a batch of scenarios over a 20 s, 1 kHz rollout, with the
rollout checkpointed in segments of ≈ √N steps (the default) and, for comparison, without
checkpointing (one segment: every step's residuals kept). Each configuration runs in its own
process so that its peak RSS is its own. Writes `experiments/results/tune_gradient_cost.json`.

    python experiments/tune_gradient_cost.py [--batch 256] [--T 20]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "results" / "tune_gradient_cost.json"


def measure(batch: int, T: float, checkpoint_every: int | None) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import jaxchair as jc
    from jaxchair.studies import tune as tune_lib

    model, controller = jc.pendulum(), jc.qsmc()
    config = jc.SimConfig(T=T)
    names = controller.gain_names
    box = jc.ScenarioBox()

    def cost(log_values, scenario):
        gains = tune_lib.gains_from_log(controller, controller.default_gains, names, log_values)
        return jc.studies.tune.scenario_cost(
            model, controller, scenario, gains, jc.TuneObjective(), config, checkpoint_every
        )[0]

    draw = tune_lib.batch_sampler(model, box, batch, jc.TABLE_2, jnp.float64)
    scenarios = draw(jax.random.PRNGKey(0))
    fn = jax.jit(
        jc.studies.tune.batch_value_and_grad(cost, jc.studies.tune.mean_risk(), scenario_clip=3.0)
    )
    x = tune_lib.log_gains(controller, controller.default_gains, names)
    start = time.perf_counter()
    jax.block_until_ready(fn(x, scenarios))
    first = time.perf_counter() - start
    times = []
    for i in range(2):
        start = time.perf_counter()
        jax.block_until_ready(fn(x + 0.01 * (i + 1), scenarios))
        times.append(time.perf_counter() - start)
    forward = jax.jit(jax.vmap(lambda s: cost(x, s)))
    jax.block_until_ready(forward(scenarios))
    start = time.perf_counter()
    jax.block_until_ready(forward(scenarios))
    forward_s = time.perf_counter() - start
    steps = batch * config.n_steps
    return {
        "batch": batch,
        "T": T,
        "checkpoint_every": checkpoint_every,
        "devices": len(jax.devices()),
        "first_call_s": first,
        "gradient_s": min(times),
        "forward_s": forward_s,
        "gradient_over_forward": min(times) / forward_s,
        "scenario_steps_per_s": steps / min(times),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--T", type=float, default=20.0)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        every = None if args.child == "default" else int(args.child)
        print(json.dumps(measure(args.batch, args.T, every)))
        return
    n_steps = round(args.T / 1e-3)
    runs = []
    # Checkpointed (default), then unchecked on a horizon short enough to fit in memory.
    plans = [
        (args.batch, args.T, "default"),
        (args.batch, 2.0, "default"),
        (args.batch, 2.0, "2000"),
    ]
    for batch, T, every in plans:
        cmd = [sys.executable, __file__, "--batch", str(batch), "--T", str(T), "--child", every]
        env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(json.dumps(runs[-1]), flush=True)
    import jax

    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(
        json.dumps(
            {"jax": jax.__version__, "cpu_count": os.cpu_count(), "n_steps": n_steps, "runs": runs},
            indent=2,
        )
        + "\n",
        encoding="utf-8",
    )
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
