"""`jaxchair bench`: the sweep engine's throughput against the baselines a user would write.

On the same scenarios (θ_b0 uniform in [-0.3, 0.3] rad, Δm_b uniform in [-20, 10] kg from a
fixed `jax.random` seed, ω_d = 10 rad/s; the pendulum model with QSMC, metrics only) it
times, in scenario-steps per second (one RK4 step of one scenario, controller included):

- `jaxchair`: the sweep engine (`jaxchair.studies.engine.Engine`: compiled, sharded over
  the local devices, vmapped), first-call compile time apart, warm-up excluded, median of
  several repeats;
- `numpy`: the plain-NumPy baseline of `jaxchair.bench._numpy` (structure of arrays,
  vectorized over scenarios, the same equations, RK4 and zero-order hold);
- `numba`: a hand-written scalar kernel of the same rollout, `prange` over scenarios on all
  cores (`jaxchair.bench._numba`), float64;
- `diffrax`: the library's vector field and controller under a vmapped `diffeqsolve` per
  step, classical RK4 from a Butcher tableau (`jaxchair.bench._diffrax`), float64;
- `scipy`: a per-scenario `scipy.integrate.solve_ivp` (RK45) loop on a small subset, one
  call per scenario per control interval with the torques held.

numba and diffrax come with `pip install jaxchair[bench]`; where one is missing its row and
its `vs` column say "skipped" (`_peers`).

The steps, one module each: the settings (`_settings`), the agreement check before any
timing (`_checks`), the timed rounds (`_timing`), the sweep-level measurements (`_sweeps`),
XLA's counts (`_flops`), the ratios and targets (`_targets`); `run_bench` runs them in that
order and returns a JSON-serializable dict (NaN written as None); `_table.format_table`
renders it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from jaxchair.bench._checks import passed, run_checks
from jaxchair.bench._flops import flops_summary
from jaxchair.bench._machine import enable_x64, load_average, machine_info, peak_rss_mib
from jaxchair.bench._scenarios import IMPLEMENTATIONS, bench_points
from jaxchair.bench._settings import BenchSettings, parse_settings, settings_record
from jaxchair.bench._sweeps import measure_sweeps
from jaxchair.bench._table import format_table
from jaxchair.bench._targets import engine_rate, judge_targets, rate_ratios
from jaxchair.bench._timing import _EngineRunner, skipped_row, time_batches, time_scipy

# `format_table` is imported here too because the CLI imports it from this module.
__all__ = ["format_table", "run_bench", "to_json_ready"]

_MEMORY_NOTE = (
    "ru_maxrss is the process's high-water mark; phases run in the order "
    "checks, scipy, then numpy, the peers and jaxchair of both dtypes interleaved per batch. tracemalloc_peak_mib (numpy rows) is what NumPy "
    "allocated during a 3-step run; xla_temp_mib (jaxchair rows) is XLA's temp buffer "
    "per device."
)


def run_bench(
    batch_sizes: Sequence[int] = (1, 16, 256, 4096, 16384),
    T: float | None = None,
    dtypes: Sequence[str] = ("float64", "float32"),
    repeats: int = 7,
    scipy_subset: tuple[int, float] = (2, 0.05),
    quick: bool = False,
    *,
    seed: int = 0,
    min_repeat_s: float = 0.5,
    check: tuple[int, float] = (8, 0.5),
    scipy_check: tuple[int, float] = (2, 0.2),
    implementations: Sequence[str] = IMPLEMENTATIONS,
    numpy_plant: dict[str, float] | None = None,
    grid: tuple[int, int, float] | None = (121, 71, 20.0),
    memory_sweep: tuple[int, float] | None = (1_000_000, 0.02),
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Time jaxchair's sweep engine, the NumPy baseline and a scipy loop; a JSON-ready dict.

    Arguments:
    - `batch_sizes`: scenarios per call (the engine's chunk size; the NumPy batch).
    - `T`: horizon of one timed engine call, seconds; default per batch size, about 2·10⁷
      scenario-steps within [100, 20000] steps. A repeat is as many calls as fill
      `min_repeat_s`; the NumPy baseline's steps are calibrated to fill it too.
    - `dtypes`: `"float64"` and/or `"float32"` (scipy runs in float64 only).
    - `repeats`: timed repeats per measurement (median reported); at each batch size the
      repeats of every implementation and dtype take turns, round by round, so a ratio is
      taken under one load (and is also reported paired by round).
    - `scipy_subset`: (scenarios, seconds) timed with the per-scenario `solve_ivp` loop.
    - `quick`: tiny batches, short horizons, few repeats (for tests and smoke runs).
    - `seed`: the `jax.random` seed of the scenarios.
    - `check`: (scenarios, seconds) of the agreement check of jaxchair and NumPy with the
      library's `simulate` (the last scenario falls); `scipy_check` likewise for scipy.
    - `implementations`: which of `jaxchair`, `numpy`, `numba`, `diffrax`, `scipy` to run
      (a peer that is not installed gets a skipped row).
    - `numpy_plant`: plant parameter overrides for the NumPy and scipy runs only: a
      deliberately wrong implementation, to see the agreement check refuse it.
    - `grid`: (θ_b0 count, Δm_b count, T) of the stability grid swept in float64 and
      float32 to compare `balanced` verdicts (`_sweeps.grid_agreement`); None skips.
    - `memory_sweep`: (scenarios, T) of a QSMC sweep run in a fresh process for its peak
      RSS (`_sweeps.sweep_peak_rss`); None skips.
    - `log`: progress messages go here (e.g. `print` to stderr); default silent.

    float64 needs `jax_enable_x64`; it is switched on here. Returns `settings`, `machine`,
    `checks` (one report per implementation and dtype), `results` (one row per
    implementation, dtype and batch: `status` `ok` / `WRONG` / `skipped`, `steps_per_s`,
    `vs_numpy`, `vs_numba`, `vs_diffrax`, `vs_scipy`, compile seconds, memory), `ratios`, `flops`, `memory`,
    `targets` and `total_s`.
    """
    started = time.perf_counter()
    enable_x64()
    s = parse_settings(
        batch_sizes=batch_sizes,
        T=T,
        dtypes=dtypes,
        repeats=repeats,
        scipy_subset=scipy_subset,
        quick=quick,
        seed=seed,
        min_repeat_s=min_repeat_s,
        check=check,
        scipy_check=scipy_check,
        implementations=implementations,
        numpy_plant=numpy_plant,
        grid=grid,
        memory_sweep=memory_sweep,
    )
    result = _measure(s, log or (lambda _msg: None))
    result["total_s"] = time.perf_counter() - started
    return to_json_ready(result)


def _measure(s: BenchSettings, say: Callable[[str], None]) -> dict[str, Any]:
    """Every step in turn: checks, timed rows, sweeps, then ratios, FLOPs and targets; the
    result less its `total_s`."""
    memory: dict[str, float] = {"start": peak_rss_mib()}
    machine = machine_info()
    runner = _EngineRunner(s.seed)
    checks = run_checks(s, runner, say)
    memory["after_checks"] = peak_rss_mib()
    rows, costs = _timed_rows(s, runner, checks, memory, say)
    engine_ok = s.runs("jaxchair") and passed(checks, "jaxchair", s.dtypes[0])
    sweeps = measure_sweeps(s, engine_ok, say)
    rows = _sorted_rows(rows, s.dtypes)
    big = s.largest_batch
    ratios = rate_ratios(rows, big)
    flops = {"engine": costs}
    if s.runs("jaxchair"):
        flops = flops_summary(costs, s.dtypes[0], big, engine_rate(rows, big))
    targets = judge_targets(rows, ratios, sweeps, runner.first_compile_s, big)
    memory["end"] = peak_rss_mib()
    machine["load_average_end"] = load_average()
    return {
        "schema": "jaxchair-bench/1",
        "settings": settings_record(s),
        "machine": machine,
        "checks": checks,
        "results": rows,
        "ratios": ratios,
        "flops": flops,
        "memory": {"ru_maxrss_mib": memory, "note": _MEMORY_NOTE},
        "sweeps": sweeps,
        "targets": targets,
    }


def _timed_rows(
    s: BenchSettings,
    runner: _EngineRunner,
    checks: dict[str, dict[str, Any]],
    memory: dict[str, float],
    say: Callable[[str], None],
) -> tuple[list[dict[str, Any]], dict[str, dict[str, Any]]]:
    """Every implementation's rows, in the order they run (scipy first, a skipped row per
    missing peer, then NumPy, the peers and the engine per batch), and the engines' XLA
    costs; `memory` gets the peak after scipy."""
    points = bench_points(s.largest_batch, s.seed)
    rows = []
    if s.runs("scipy"):
        rows.append(time_scipy(s, points, passed(checks, "scipy", "float64"), say))
        memory["after_scipy"] = peak_rss_mib()
    rows += [skipped_row(name) for name in s.missing_peers]
    batch_rows, costs = time_batches(s, runner, points, checks, say)
    return rows + batch_rows, costs


def _sorted_rows(rows: list[dict[str, Any]], dtypes: Sequence[str]) -> list[dict[str, Any]]:
    """The table's order: by implementation, then dtype as given, then batch."""
    rank = {d: i for i, d in enumerate(dtypes)}
    return sorted(
        rows,
        key=lambda r: (IMPLEMENTATIONS.index(r["impl"]), rank.get(r["dtype"], -1), r["batch"] or 0),
    )


def to_json_ready(value: Any) -> Any:
    """Plain JSON types throughout: NumPy scalars unwrapped, NaN / inf as None."""
    if isinstance(value, dict):
        return {str(k): to_json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json_ready(v) for v in value]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.ndarray):
        return to_json_ready(value.tolist())
    return value
