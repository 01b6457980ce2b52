"""XLA's own counts: FLOPs, transcendentals, sines and memory of the compiled engine, and of
exactly one closed-loop step; best effort, never fatal to a benchmark."""

from __future__ import annotations

import re
from typing import Any

import jax
import jax.numpy as jnp

from jaxchair.bench._scenarios import CONTROLLER, DT, MIN_STEPS, MODEL, OMEGA_D, bench_points
from jaxchair.sim import SimConfig

_NOTE = (
    "`per_scenario_step`: XLA cost_analysis of the engine's compiled batch, per "
    "device, divided by the scenarios per device and by the RK4 steps per while-loop "
    "body. XLA counts a loop body once whatever its trip count, and a blocked chunk "
    "(lax.map over blocks) nests the step loop in a second loop, so this undercounts "
    "by the blocks per device. `isolated_step` compiles exactly one step of the "
    "library's closed_loop (controller + RK4 + metrics update); `achieved_gflop_s` "
    "is that count times the engine's float64 rate at the largest batch."
)


def flops_summary(
    costs: dict[str, dict[str, Any]], precision: str, batch: int, rate: float | None
) -> dict[str, Any]:
    """bench.json's `flops`: the engines' `costs` (by `dtype/batch`), one isolated step's
    count in `precision`, and that count times `rate` (the engine at `batch`) in GFLOP/s."""
    flops: dict[str, Any] = {"engine": costs}
    try:
        flops["isolated_step"] = isolated_step_flops(precision)
    except Exception as exc:  # noqa: BLE001 - analysis is best effort
        flops["isolated_step"] = {"error": repr(exc)}
    main = costs.get(f"float64/{batch}") or costs.get(f"{precision}/{batch}") or {}
    flops["per_scenario_step"] = main.get("xla_flops_per_scenario_step")
    # Evidence for "XLA counts the loop body once": the same count per call whatever the
    # number of steps.
    per_call = [
        (c["steps"], c["xla_flops_per_call_per_scenario"])
        for c in costs.values()
        if c.get("xla_flops_per_call_per_scenario")
    ]
    if len({n for n, _ in per_call}) > 1:
        counts = [f for _, f in per_call]
        flops["loop_body_counted_once"] = max(counts) / min(counts) < 1.5
    iso_step = flops["isolated_step"].get("xla_flops_per_scenario_step")
    flops["achieved_gflop_s"] = iso_step * rate / 1e9 if iso_step and rate else None
    flops["note"] = _NOTE
    return flops


def engine_cost(engine: Any) -> dict[str, Any]:
    """XLA's cost and memory analysis of the engine's compiled batch, per scenario."""
    fn = engine.compile(CONTROLLER)
    n_dev = len(engine.devices)
    per_device = engine.chunk_size / n_dev
    steps = engine.spec.config.n_steps
    out: dict[str, Any] = {"devices": n_dev, "steps": steps}
    try:
        cost = _first(fn.cost_analysis())
        text = fn.as_text()
    except Exception as exc:  # noqa: BLE001 - analysis is best effort, never fatal
        out["error"] = repr(exc)
        return out
    trips = [int(t) for t in re.findall(r'"known_trip_count":\{"n":"(\d+)"\}', text)]
    main_trip = max(trips) if trips else None
    # XLA counts a while loop's body once, whatever its trip count; an unrolled scan holds
    # `steps / trip count` steps per body.
    steps_per_body = steps / main_trip if main_trip else 1.0
    flops, trans = cost.get("flops"), cost.get("transcendentals")
    out.update(
        {
            "xla_flops_per_call_per_scenario": None if flops is None else flops / per_device,
            "xla_flops_per_scenario_step": None
            if flops is None
            else flops / per_device / steps_per_body,
            "xla_transcendentals_per_scenario_step": None
            if trans is None
            else trans / per_device / steps_per_body,
            "loop_trip_count": main_trip,
            "steps_per_loop_body": steps_per_body,
            **_trig_ops(text),
        }
    )
    out["xla_bytes"] = _xla_bytes(fn)
    return out


def _xla_bytes(fn: Any) -> dict[str, int] | None:
    try:
        mem = fn.memory_analysis()
        return {
            "argument": int(mem.argument_size_in_bytes),
            "output": int(mem.output_size_in_bytes),
            "temp": int(mem.temp_size_in_bytes),
        }
    except Exception:  # noqa: BLE001
        return None


def isolated_step_flops(precision: str = "float64", batch: int = 8) -> dict[str, Any]:
    """XLA's count for exactly one closed-loop step (controller, RK4, metrics update) of
    the library's `closed_loop`, vmapped over `batch` scenarios: per scenario-step."""
    from jaxchair.control import get_controller
    from jaxchair.physics import get_model
    from jaxchair.sim import closed_loop, make_scenario

    dtype = jnp.float64 if precision == "float64" else jnp.float32
    model, controller = get_model(MODEL), get_controller(CONTROLLER)
    sim = closed_loop(model, controller, SimConfig(T=MIN_STEPS * DT, dt=DT))
    gains = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), controller.default_gains)

    def init(theta_b0, delta_m_b):
        s = make_scenario(
            model, theta_b0=theta_b0, omega_d=OMEGA_D, delta_m_b=delta_m_b, dtype=dtype
        )
        return sim.init(s, gains), s

    points = bench_points(batch)
    carry, scen = jax.vmap(init)(
        jnp.asarray(points["theta_b0"], dtype), jnp.asarray(points["delta_m_b"], dtype)
    )
    step = jax.jit(jax.vmap(lambda c, s: sim.step(c, s, gains)[0]))
    compiled = step.lower(carry, scen).compile()
    cost = _first(compiled.cost_analysis())
    return {
        "xla_flops_per_scenario_step": cost.get("flops", float("nan")) / batch,
        "xla_transcendentals_per_scenario_step": cost.get("transcendentals", float("nan")) / batch,
        **_trig_ops(compiled.as_text()),
    }


def _first(cost: Any) -> Any:
    """`cost_analysis()`'s dict (older JAX returns a list of one per computation)."""
    return cost[0] if isinstance(cost, (list, tuple)) else cost


def _trig_ops(hlo_text: str) -> dict[str, int]:
    """The sine and cosine ops in a compiled computation's HLO text."""
    return {
        "hlo_sine_ops": len(re.findall(r"\bsine\(", hlo_text)),
        "hlo_cosine_ops": len(re.findall(r"\bcosine\(", hlo_text)),
    }
