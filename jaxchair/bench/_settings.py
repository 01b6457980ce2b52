"""`run_bench`'s arguments, checked and with `quick` applied, and their record in bench.json."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from jaxchair.bench._peers import PEERS
from jaxchair.bench._scenarios import (
    CONTROLLER,
    DELTA_M_B_RANGE,
    DT,
    FALLING_SCENARIO,
    IMPLEMENTATIONS,
    MODEL,
    OMEGA_D,
    THETA_B0_RANGE,
)

FLOAT64_RTOL = 1e-9  # two float64 implementations of the same arithmetic (the peers too)
FLOAT32_RTOL = 1e-3  # a float32 run against the float64 reference
SCIPY_RTOL = 1e-5  # RK45 at rtol = atol = 1e-10 against fixed-step RK4
SCIPY_TOL = 1e-10  # solve_ivp's rtol and atol


@dataclasses.dataclass(frozen=True)
class BenchSettings:
    """What one benchmark run measures (see `run_bench` for each field)."""

    batch_sizes: tuple[int, ...]
    T: float | None
    dtypes: tuple[str, ...]
    repeats: int
    scipy_subset: tuple[int, float]
    quick: bool
    seed: int
    min_repeat_s: float
    check: tuple[int, float]
    scipy_check: tuple[int, float]
    implementations: Sequence[str]
    numpy_plant: dict[str, float] | None
    grid: tuple[int, int, float] | None
    memory_sweep: tuple[int, float] | None

    @property
    def largest_batch(self) -> int:
        """The batch the targets are judged at."""
        return max(self.batch_sizes)

    def runs(self, impl: str) -> bool:
        return impl in self.implementations

    @property
    def available_peers(self) -> tuple[str, ...]:
        """The peers (`_peers.PEERS`) asked for and importable."""
        return tuple(n for n, p in PEERS.items() if self.runs(n) and p.version() is not None)

    @property
    def missing_peers(self) -> tuple[str, ...]:
        """The peers asked for but not installed: their rows say skipped."""
        return tuple(n for n in PEERS if self.runs(n) and n not in self.available_peers)


def parse_settings(**arguments: Any) -> BenchSettings:
    """`run_bench`'s arguments as settings: `quick` shrinks every size; then all are checked."""
    s = BenchSettings(**arguments)
    if s.quick:
        s = dataclasses.replace(
            s,
            repeats=2,
            min_repeat_s=min(s.min_repeat_s, 0.05),
            batch_sizes=(4,),  # the check's engine is reused for the timing
            T=0.3,
            check=(4, 0.3),
            scipy_check=(1, 0.02),
            scipy_subset=(1, 0.01),
            grid=(11, 7, 5.0) if s.grid else None,
            memory_sweep=(2000, 0.01) if s.memory_sweep else None,
        )
    s = dataclasses.replace(
        s, batch_sizes=tuple(int(b) for b in s.batch_sizes), dtypes=tuple(s.dtypes)
    )
    unknown = set(s.dtypes) - {"float64", "float32"}
    if unknown or not s.dtypes:
        raise ValueError(f"run_bench: dtypes must be float64 and/or float32, got {s.dtypes}")
    if any(b < 1 for b in s.batch_sizes) or not s.batch_sizes:
        raise ValueError(f"run_bench: batch sizes must be >= 1, got {s.batch_sizes}")
    unknown_impl = set(s.implementations) - set(IMPLEMENTATIONS)
    if unknown_impl:
        raise ValueError(f"run_bench: unknown implementation(s) {sorted(unknown_impl)}")
    return s


def settings_record(s: BenchSettings) -> dict[str, Any]:
    """bench.json's `settings`: what was run, the scenarios and the tolerances."""
    return {
        "model": MODEL,
        "controller": CONTROLLER,
        "mode": "metrics-only",
        "unit": "scenario-steps/s (one RK4 step of one scenario, controller included)",
        "scenarios": {
            "theta_b0": ["uniform", *THETA_B0_RANGE],
            "delta_m_b": ["uniform", *DELTA_M_B_RANGE],
            "omega_d": OMEGA_D,
            "seed": s.seed,
        },
        "dt": DT,
        "batch_sizes": list(s.batch_sizes),
        "T": s.T,
        "dtypes": list(s.dtypes),
        "repeats": s.repeats,
        "min_repeat_s": s.min_repeat_s,
        "check": {"scenarios": s.check[0], "T": s.check[1], "falling": FALLING_SCENARIO},
        "scipy_check": {"scenarios": s.scipy_check[0], "T": s.scipy_check[1]},
        "scipy_subset": {"scenarios": s.scipy_subset[0], "T": s.scipy_subset[1]},
        "tolerances": {
            "float64": FLOAT64_RTOL,
            "peers": FLOAT64_RTOL,
            "float32": FLOAT32_RTOL,
            "scipy": SCIPY_RTOL,
            "scipy_solve_ivp_rtol_atol": SCIPY_TOL,
        },
        "implementations": list(s.implementations),
        "numpy_plant": s.numpy_plant,
        "grid": None if s.grid is None else {"counts": list(s.grid[:2]), "T": s.grid[2]},
        "memory_sweep": None
        if s.memory_sweep is None
        else {"samples": s.memory_sweep[0], "T": s.memory_sweep[1]},
        "quick": s.quick,
    }
