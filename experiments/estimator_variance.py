"""Variance and bias of `tune`'s gradient estimators, on a six-gain or a real-world problem.

At fixed parameters (the paper's QSMC gains, in log space), each estimator
(`FirstOrder`, `ShortHorizon`, `ZerothOrder`, `Blend`) gives the batch gradient of `batches`
independent batches of `batch` scenarios from the ramp box of
`experiments/results/qsmc_ramp_tune` (θ_b0 ±0.1, Δm_b −30..40, ω_d 4, slope ±0.083),
on a shortened horizon (`--T`, default 2 s: the measurement must stay minutes on a CPU).
Reported per estimator: the scenario-steps one call simulates, its seconds, the trace of
the covariance of the batch gradient over the batches (and that times the scenario-steps,
the variance at an equal budget of simulated steps), and the bias of the mean gradient
against two references on the same scenarios: a central finite difference of the
σ-smoothed objective (common directions, `--fd-samples` of them) and of the plain one.
Each estimator runs raw (`scenario_clip=None`) and as `tune` runs it by default
(`scenario_clip=3`: each scenario's gradient at most 3× the batch median's). Writes
`experiments/results/estimators_qsmc.json`.

`--problem lqi-realworld` measures instead on issue 25's real-world box (every effect on;
`realworld_heldout.py`'s box) at the pendulum chair's LQI weights (nine, in log space),
over the full 20 s horizon by default of that problem: the problem `jaxchair tune` was run
on for `lqi_pm`. It writes `experiments/results/estimators_lqi_realworld.json`.

    python experiments/estimator_variance.py [--problem qsmc-ramp|lqi-realworld] [--T 2] \
        [--batch 4] [--batches 6]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = {
    "qsmc-ramp": HERE / "results" / "estimators_qsmc.json",
    "lqi-realworld": HERE / "results" / "estimators_lqi_realworld.json",
}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--problem", choices=sorted(OUT), default="qsmc-ramp")
    p.add_argument("--T", type=float, default=None, help="default 2 (qsmc-ramp), 20")
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--batches", type=int, default=6)
    p.add_argument("--sigma", type=float, default=0.05)
    p.add_argument("--samples", type=int, default=4)
    p.add_argument("--fd-samples", type=int, default=8)
    p.add_argument("--fd-step", type=float, default=0.01)
    p.add_argument("--window", type=float, default=0.5)
    p.add_argument("--windows", type=int, default=4)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    realworld = args.problem == "lqi-realworld"
    args.T = args.T if args.T is not None else (20.0 if realworld else 2.0)
    args.out = args.out or OUT[args.problem]

    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    import jaxchair as jc
    from jaxchair.studies import tune as t

    model = jc.pendulum()
    if realworld:
        sys.path.insert(0, str(HERE))
        from realworld_heldout import real_world_box

        controller, box = jc.lqi_pm(), real_world_box(noise_seed=0)
        config = jc.SimConfig(T=args.T, delay_periods=5)
        problem_text = "lqi_pm weights, issue 25's real-world box, mean risk, default weights"
    else:
        controller = jc.qsmc()
        config = jc.SimConfig(T=args.T)
        box = t.ScenarioBox(
            theta_b0=(-0.1, 0.1),
            delta_m_b=(-30.0, 40.0),
            omega_d=4.0,
            params={"slope": (-0.083, 0.083)},
        )
        problem_text = "QSMC six gains, ramp box (qsmc_ramp_tune), mean risk, paper's gains"
    names = controller.gain_names
    objective = t.TuneObjective(verdict="tracking") if realworld else t.TuneObjective()

    def gains_of(x):
        return t.gains_from_log(controller, controller.default_gains, names, x)

    def cost(x, scenario):
        return t.scenario_cost(model, controller, scenario, gains_of(x), objective, config)[0]

    problems = {
        clip: t.CostProblem(cost, model, controller, objective, config, gains_of, None, clip)
        for clip in (None, 3.0)
    }
    x = t.log_gains(controller, controller.default_gains, names)
    draw = t.batch_sampler(model, box, args.batch, jc.TABLE_2, jnp.float64)
    batches = [draw(jax.random.PRNGKey(100 + k)) for k in range(args.batches)]
    risk = t.mean_risk()
    estimators = {
        "first-order": t.FirstOrder(),
        "short-horizon": t.ShortHorizon(window_s=args.window, windows=args.windows),
        "zeroth-order": t.ZerothOrder(sigma=args.sigma, samples=args.samples),
        "blend": t.Blend(sigma=args.sigma, samples=args.samples),
    }

    # References on all the scenarios together: central differences of the plain mean cost
    # and of the σ-smoothed one (the same directions at +h and −h: common random numbers).
    every = jax.tree_util.tree_map(lambda *v: jnp.concatenate(v), *batches)
    n, d, h = args.batch * args.batches, x.size, args.fd_step
    eps = jax.random.normal(jax.random.PRNGKey(7), (args.fd_samples, d), jnp.float64)
    per = jax.jit(jax.vmap(jax.vmap(cost, in_axes=(None, 0)), in_axes=(0, None)))

    def central(points_fn):
        rows = []
        for j in range(d):
            e = jnp.zeros(d).at[j].set(h)
            up = np.nanmean(np.asarray(per(points_fn(x + e), every)))
            down = np.nanmean(np.asarray(per(points_fn(x - e), every)))
            rows.append((up - down) / (2 * h))
        return np.asarray(rows)

    started = time.perf_counter()
    plain = central(lambda y: y[None, :])
    smoothed = central(lambda y: y[None, :] + args.sigma * eps)
    reference_seconds = time.perf_counter() - started

    results = {}
    for (name, est), clip in [(item, clip) for clip in problems for item in estimators.items()]:
        label = name if clip is None else f"{name}, clip {clip:g}"
        problem = problems[clip]
        fn = jax.jit(lambda y, sc, key, e=est, p=problem: e.estimate(p, risk, y, sc, key))
        jax.block_until_ready(fn(x, batches[0], jax.random.PRNGKey(0)))  # compile
        grads, seconds, dropped, weights = [], [], 0, []
        for k, sc in enumerate(batches):
            start = time.perf_counter()
            out = jax.block_until_ready(fn(x, sc, jax.random.PRNGKey(k)))
            seconds.append(time.perf_counter() - start)
            grads.append(np.asarray(out.grad))
            dropped += int(out.n_dropped)
            weights.append(np.asarray(out.weight))
        g = np.stack(grads)
        steps = est.scenario_steps(args.batch, config)
        var = float(np.trace(np.atleast_2d(np.cov(g.T))))
        mean = g.mean(axis=0)
        results[label] = {
            "estimator": t.estimator_text(est),
            "scenario_clip": clip,
            "scenario_steps_per_call": steps,
            "seconds_per_call": float(np.median(seconds)),
            "variance_trace": var,
            "variance_trace_x_steps": var * steps,
            "mean_grad": mean.tolist(),
            "bias_vs_smoothed_fd": float(np.linalg.norm(mean - smoothed)),
            "bias_vs_plain_fd": float(np.linalg.norm(mean - plain)),
            "standard_error_of_mean": float(np.sqrt(var / args.batches)),
            "dropped": dropped,
            "mean_first_order_weight": float(np.mean(np.concatenate(weights))),
        }
        print(label, json.dumps(results[label]), file=sys.stderr)

    doc = {
        "command": "python experiments/estimator_variance.py " + " ".join(argv or sys.argv[1:]),
        "problem": problem_text,
        "T": args.T,
        "batch": args.batch,
        "batches": args.batches,
        "scenarios": n,
        "sigma": args.sigma,
        "fd_samples": args.fd_samples,
        "fd_step": args.fd_step,
        "scenario_clip": [None, 3.0],
        "reference": {
            "plain_fd": plain.tolist(),
            "smoothed_fd": smoothed.tolist(),
            "norm_plain_fd": float(np.linalg.norm(plain)),
            "norm_smoothed_fd": float(np.linalg.norm(smoothed)),
            "seconds": reference_seconds,
        },
        "estimators": results,
        "jax": jax.__version__,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    return doc


if __name__ == "__main__":
    main()
