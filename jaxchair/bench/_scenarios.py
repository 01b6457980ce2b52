"""What the benchmark runs: its scenarios, its sweep spec and the steps of one timed call."""

from __future__ import annotations

from typing import Any

import numpy as np

CONTROLLER = "qsmc"
MODEL = "pendulum"
OMEGA_D = 10.0
THETA_B0_RANGE = (-0.3, 0.3)
DELTA_M_B_RANGE = (-20.0, 10.0)
DT = 1e-3
# A scenario that falls within the check horizon (at t = 0.248 s), so the checks cover the
# alive masking and the freezing after a fall.
FALLING_SCENARIO = {"theta_b0": 1.3, "delta_m_b": 20.0}

# Steps per compiled call: about this many scenario-steps, within [MIN, MAX] steps (MAX is
# the paper-like 20 s horizon). Real sweeps make calls of 20 s horizons, and short calls
# undersold float32 (BENCHMARKS.md).
ENGINE_TARGET_SCENARIO_STEPS = 20_000_000
MIN_STEPS, MAX_STEPS = 100, 20_000

IMPLEMENTATIONS = ("jaxchair", "numpy", "numba", "diffrax", "scipy")


def bench_spec(n: int, steps: int, precision: str, seed: int = 0) -> Any:
    """The benchmark's `SweepSpec`: `n` random scenarios, a horizon of `steps` steps."""
    from jaxchair.sim import SimConfig
    from jaxchair.studies.spec import RandomAxis, SweepSpec

    return SweepSpec(
        controllers=(CONTROLLER,),
        random=(
            RandomAxis("theta_b0", "uniform", *THETA_B0_RANGE),
            RandomAxis("delta_m_b", "uniform", *DELTA_M_B_RANGE),
        ),
        samples=n,
        seed=seed,
        fixed={"omega_d": OMEGA_D},
        config=SimConfig(T=steps * DT, dt=DT),
        precision=precision,
        chunk_size=n,
    )


def bench_points(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """The benchmark's `n` scenarios (float64): `theta_b0`, `delta_m_b` (`sample_points`)."""
    from jaxchair.studies.sweep import sample_points

    return sample_points(bench_spec(n, MIN_STEPS, "float64", seed))


def check_points(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """`n` check scenarios: the first `n - 1` benchmark scenarios and one that falls."""
    points = bench_points(max(n - 1, 1), seed)
    return {k: np.concatenate([v[: n - 1], [FALLING_SCENARIO[k]]])[-n:] for k, v in points.items()}


def steps_for_batch(batch: int, T: float | None = None) -> int:
    """Steps of one timed engine call: from `T` if given, else ~2e7 scenario-steps."""
    if T is not None:
        return max(1, round(T / DT))
    return int(min(MAX_STEPS, max(MIN_STEPS, ENGINE_TARGET_SCENARIO_STEPS // batch)))
