"""The timed runs: the scipy loop, then NumPy, the peers (numba, diffrax: float64 only) and
the engine in interleaved rounds per batch.

One repeat of each (implementation, dtype) in turn, then the next round: a slow spell on a
shared machine then hits both sides of every ratio at a batch alike (engine against NumPy,
float32 against float64). Warm-ups and calibrations come first.
"""

from __future__ import annotations

import math
import statistics
import time
import tracemalloc
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import jax
import numpy as np

from jaxchair.bench._checks import PEER_CONFIG, SCIPY_TOL, WRONG, passed
from jaxchair.bench._flops import engine_cost
from jaxchair.bench._machine import peak_rss_mib
from jaxchair.bench._numpy import simulate_numpy, solve_ivp_integrator
from jaxchair.bench._peers import PEERS, SKIP_NOTE
from jaxchair.bench._scenarios import (
    CONTROLLER,
    DT,
    MAX_STEPS,
    OMEGA_D,
    bench_spec,
    steps_for_batch,
)
from jaxchair.sim import SimConfig

if TYPE_CHECKING:
    from jaxchair.bench._settings import BenchSettings

# A prepared measurement: one repeat to time, and what makes its row from the repeats' times.
Prepared = tuple[Callable[[], None], Callable[[list[float]], dict[str, Any]]]


class _EngineRunner:
    """One compiled engine per (precision, batch, steps), with a timed call on device data."""

    def __init__(self, seed: int) -> None:
        self.seed = seed
        self._engines: dict[tuple[str, int, int], Any] = {}
        self.first_compile_s: float | None = None

    def engine(self, precision: str, batch: int, steps: int) -> Any:
        from jaxchair.studies.engine import Engine

        key = (precision, batch, steps)
        if key not in self._engines:
            spec = bench_spec(batch, steps, precision, self.seed)
            engine = Engine(spec, chunk_size=batch, devices=jax.local_devices())
            engine.compile(CONTROLLER)
            if self.first_compile_s is None:
                self.first_compile_s = engine.compile_seconds[CONTROLLER]
            self._engines[key] = engine
        return self._engines[key]

    def metrics(self, precision: str, points: dict[str, np.ndarray], steps: int) -> dict:
        n = len(points["theta_b0"])
        return self.engine(precision, n, steps).run(CONTROLLER, points)

    def timed_call(self, engine: Any, points: dict[str, np.ndarray]) -> Callable[[], None]:
        """A call of the compiled batch on arrays already on the devices (or, should the
        engine's internals change, of its public `run`, transfers included)."""
        fn = engine.compile(CONTROLLER)
        try:
            dtype = np.float64 if engine.spec.precision == "float64" else np.float32
            batch = {
                k: jax.device_put(
                    np.asarray(points[k], dtype=dtype), engine.sharding_of(CONTROLLER)
                )
                for k in engine.spec.axes
            }
        except AttributeError:

            def run_public() -> None:
                engine.run(CONTROLLER, points)

            return run_public

        def call() -> None:
            jax.block_until_ready(fn(batch))

        return call


# -- the scipy loop --------------------------------------------------------------------------


def time_scipy(
    s: BenchSettings, points: dict[str, np.ndarray], ok: bool, say: Callable[[str], None]
) -> dict[str, Any]:
    """The per-scenario `solve_ivp` loop's row, on the settings' `scipy_subset` of `points`
    (at most 3 repeats: it is slow); `ok`: it passed its check (else a `WRONG` row)."""
    n_sc, t_sc = s.scipy_subset
    if not ok:
        return _row("scipy", "float64", n_sc, status=WRONG)
    steps = steps_for_batch(1, t_sc)
    th, dm = points["theta_b0"][:n_sc], points["delta_m_b"][:n_sc]
    config = SimConfig(T=steps * DT, dt=DT)

    def run_sc() -> None:
        integrator = solve_ivp_integrator(SCIPY_TOL, SCIPY_TOL)
        simulate_numpy(th, dm, OMEGA_D, config=config, integrator=integrator)

    run_sc()  # warm-up
    repeats = max(1, min(3, s.repeats))
    times = _time_repeats(run_sc, repeats)
    median, best, rate = _rate(n_sc, steps, 1, times)
    row = _row(
        "scipy",
        "float64",
        n_sc,
        steps=steps,
        calls_per_repeat=1,
        repeats=repeats,
        median_s=median,
        min_s=best,
        steps_per_s=rate,
        peak_rss_mib=peak_rss_mib(),
        note=f"solve_ivp RK45 rtol=atol={SCIPY_TOL:g}, one call per scenario "
        "per 1 ms control interval",
    )
    say(f"scipy    float64 batch {n_sc:>6}: {rate:.3g} scenario-steps/s")
    return row


def _time_repeats(call: Callable[[], None], repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return times


# -- NumPy and the engine, interleaved -------------------------------------------------------


def time_batches(
    s: BenchSettings,
    runner: _EngineRunner,
    points: dict[str, np.ndarray],
    checks: dict[str, dict[str, Any]],
    say: Callable[[str], None],
) -> tuple[list[dict[str, Any]], dict[str, dict[str, Any]]]:
    """NumPy's and the engine's rows at each batch size of the settings `s` (a `WRONG` row
    for one that failed its check), and XLA's cost of each engine, by `dtype/batch`."""
    rows: list[dict[str, Any]] = []
    costs: dict[str, dict[str, Any]] = {}

    def prepare(impl: str, dtype: str, batch: int) -> Prepared:
        if impl == "numpy":
            return _prepare_numpy(points, dtype, batch, s.min_repeat_s, say)
        if impl in PEERS:
            return _prepare_peer(impl, points, batch, s.min_repeat_s, say)
        steps = steps_for_batch(batch, s.T)
        return _prepare_engine(runner, points, dtype, batch, steps, s.min_repeat_s, costs, say)

    for batch in s.batch_sizes:
        prepared: dict[tuple[str, str], Prepared] = {}
        for dtype in s.dtypes:
            # The peers run in float64 only.
            peers = s.available_peers if dtype == "float64" else ()
            for impl in ("numpy", *peers, "jaxchair"):
                if not s.runs(impl):
                    continue
                if passed(checks, impl, dtype):
                    prepared[impl, dtype] = prepare(impl, dtype, batch)
                else:
                    rows.append(_row(impl, dtype, batch, status=WRONG))
        times = _interleaved_rounds(prepared, s.repeats)
        rows += [finish(times[key]) for key, (_repeat, finish) in prepared.items()]
    return rows, costs


def _interleaved_rounds(
    prepared: dict[tuple[str, str], Prepared], repeats: int
) -> dict[tuple[str, str], list[float]]:
    """Each prepared repeat's times: `repeats` rounds, each timing every one once."""
    times: dict[tuple[str, str], list[float]] = {key: [] for key in prepared}
    for _ in range(repeats):
        for key, (repeat, _finish) in prepared.items():
            start = time.perf_counter()
            repeat()
            times[key].append(time.perf_counter() - start)
    return times


def _prepare_numpy(
    points: dict[str, np.ndarray],
    dtype: str,
    batch: int,
    min_repeat_s: float,
    say: Callable[[str], None],
) -> Prepared:
    """NumPy at `batch`: its memory traced on a 3-step run (also the warm-up), then as many
    steps as fill `min_repeat_s`, from a calibration run."""
    th = points["theta_b0"][:batch].astype(np.dtype(dtype))
    dm = points["delta_m_b"][:batch].astype(np.dtype(dtype))

    def run_np(steps: int) -> None:
        simulate_numpy(th, dm, OMEGA_D, config=SimConfig(T=steps * DT, dt=DT))

    tracemalloc.start()
    run_np(3)
    traced_peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    steps = _calibrated_steps(run_np, 5 if batch > 1024 else 50, min_repeat_s)

    def finish(times: list[float]) -> dict[str, Any]:
        return _stepped_row(
            "numpy", dtype, batch, steps, times, say, tracemalloc_peak_mib=traced_peak
        )

    return lambda: run_np(steps), finish


def _calibrated_steps(run: Callable[[int], Any], calib: int, min_repeat_s: float) -> int:
    """The steps of one call of `run(steps)` that fill `min_repeat_s`, from a `calib`-step
    call (at least 10, at most the 20 s horizon)."""
    t0 = time.perf_counter()
    run(calib)
    per_step = (time.perf_counter() - t0) / calib
    return int(min(MAX_STEPS, max(10, math.ceil(min_repeat_s / per_step))))


def _stepped_row(
    impl: str,
    dtype: str,
    batch: int,
    steps: int,
    times: list[float],
    say: Callable[[str], None],
    **fields: Any,
) -> dict[str, Any]:
    """The row of an implementation timed as one `steps`-step call per repeat."""
    timing = _timing_fields(batch, steps, 1, times)
    say(f"{impl:<8} {dtype} batch {batch:>6}: {timing['steps_per_s']:.3g} scenario-steps/s")
    return _row(
        impl,
        dtype,
        batch,
        steps=steps,
        calls_per_repeat=1,
        repeats=len(times),
        **timing,
        peak_rss_mib=peak_rss_mib(),
        **fields,
    )


def _prepare_peer(
    name: str,
    points: dict[str, np.ndarray],
    batch: int,
    min_repeat_s: float,
    say: Callable[[str], None],
) -> Prepared:
    """A peer at `batch` (float64): its first call (compile, or numba's load from its disk
    cache) timed apart, then as many steps as fill `min_repeat_s`, from a calibration run
    (the horizon is a run-time argument of both peers)."""
    th, dm = points["theta_b0"][:batch], points["delta_m_b"][:batch]
    run, workers = PEERS[name].load_runner()(
        th, dm, OMEGA_D, controller=CONTROLLER, config=PEER_CONFIG
    )
    t0 = time.perf_counter()
    run(3)
    compile_s = time.perf_counter() - t0
    steps = _calibrated_steps(run, max(10, min(200, 200_000 // batch)), min_repeat_s)

    def finish(times: list[float]) -> dict[str, Any]:
        note = PEERS[name].describe
        return _stepped_row(
            name,
            "float64",
            batch,
            steps,
            times,
            say,
            compile_s=compile_s,
            devices=workers,
            note=note,
        )

    return lambda: run(steps), finish


def _prepare_engine(
    runner: _EngineRunner,
    points: dict[str, np.ndarray],
    dtype: str,
    batch: int,
    steps: int,
    min_repeat_s: float,
    costs: dict[str, dict[str, Any]],
    say: Callable[[str], None],
) -> Prepared:
    """The engine at `batch`: compiled, warmed up, as many calls as fill `min_repeat_s`;
    its row's `finish` also records XLA's cost of the engine in `costs`."""
    engine = runner.engine(dtype, batch, steps)
    call = runner.timed_call(engine, {k: v[:batch] for k, v in points.items()})
    calls = _warm_up(call, min_repeat_s)

    def repeat() -> None:
        for _ in range(calls):
            call()

    def finish(times: list[float]) -> dict[str, Any]:
        timing = _timing_fields(batch, steps, calls, times)
        cost = engine_cost(engine)
        costs[f"{dtype}/{batch}"] = cost
        xla = cost.get("xla_bytes") or {}
        compile_s = engine.compile_seconds[CONTROLLER]
        say(
            f"jaxchair {dtype} batch {batch:>6}: {timing['steps_per_s']:.3g} scenario-steps/s "
            f"(compile {compile_s:.2f} s, {len(engine.devices)} device(s))"
        )
        return _row(
            "jaxchair",
            dtype,
            batch,
            steps=steps,
            calls_per_repeat=calls,
            repeats=len(times),
            **timing,
            compile_s=compile_s,
            devices=len(engine.devices),
            peak_rss_mib=peak_rss_mib(),
            xla_temp_mib=xla["temp"] / 2**20 if xla else None,
            xla_flops_per_scenario_step=cost.get("xla_flops_per_scenario_step"),
        )

    return repeat, finish


def _warm_up(call: Callable[[], None], min_repeat_s: float) -> int:
    """Calls for at least `min_repeat_s`, excluded from the timing (the first calls of a new
    batch shape run slower than later ones); the calls that fill a repeat, from the last."""
    warm_start = time.perf_counter()
    while True:
        t0 = time.perf_counter()
        call()
        warm = time.perf_counter() - t0
        if t0 - warm_start >= min_repeat_s:
            break
    return max(1, math.ceil(min_repeat_s / max(warm, 1e-9)))


# -- rows and their statistics ---------------------------------------------------------------


def _row(impl: str, dtype: str, batch: int | None, **fields: Any) -> dict[str, Any]:
    """A row of bench.json's `results`: every field, None unless given."""
    row = {
        "impl": impl,
        "dtype": dtype,
        "batch": batch,
        "status": "ok",
        "steps": None,
        "calls_per_repeat": None,
        "repeats": None,
        "median_s": None,
        "min_s": None,
        "steps_per_s": None,
        "repeat_steps_per_s": None,
        "compile_s": None,
        "vs_numpy": None,
        "vs_numba": None,
        "vs_diffrax": None,
        "vs_scipy": None,
        "devices": None,
        "peak_rss_mib": None,
        "tracemalloc_peak_mib": None,
        "xla_temp_mib": None,
        "xla_flops_per_scenario_step": None,
        "note": None,
    }
    row.update(fields)
    return row


def skipped_row(impl: str, note: str = SKIP_NOTE) -> dict[str, Any]:
    """The row of an implementation that is not run (a peer not installed), with why."""
    return _row(impl, "float64", None, status="skipped", note=note)


def _rate(batch: int, steps: int, calls: int, times: list[float]) -> tuple[float, float, float]:
    median = statistics.median(times)
    return median, min(times), batch * steps * calls / median


def _timing_fields(batch: int, steps: int, calls: int, times: list[float]) -> dict[str, Any]:
    """A timed row's `median_s`, `min_s`, `steps_per_s` and per-repeat rates."""
    median, best, rate = _rate(batch, steps, calls, times)
    return {
        "median_s": median,
        "min_s": best,
        "steps_per_s": rate,
        "repeat_steps_per_s": [batch * steps * calls / t for t in times],
    }


def paired_ratio(row: dict[str, Any], base: dict[str, Any]) -> dict[str, float] | None:
    """`row`'s rate over `base`'s, round by round: the median and range of the per-round
    ratios. Rows timed in the same interleaved rounds share each round's machine state, so
    this cancels slow spells longer than a round, which the ratio of medians does not."""
    a, b = row.get("repeat_steps_per_s"), base.get("repeat_steps_per_s")
    if not a or not b or len(a) != len(b):
        return None
    per_round = [x / y for x, y in zip(a, b, strict=True)]
    return {"median": statistics.median(per_round), "min": min(per_round), "max": max(per_round)}


def repeat_spread(row: dict[str, Any] | None) -> float | None:
    """Slowest repeat's time over the fastest's, minus one: how much the machine moved."""
    rates = (row or {}).get("repeat_steps_per_s")
    return max(rates) / min(rates) - 1 if rates else None
