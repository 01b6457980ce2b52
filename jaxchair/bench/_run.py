"""`jaxchair bench`: the sweep engine's throughput against the baselines a user would write.

On the same scenarios (θ_b0 uniform in [-0.3, 0.3] rad, Δm_b uniform in [-20, 10] kg from a
fixed `jax.random` seed, ω_d = 10 rad/s; the pendulum model with QSMC, metrics only) it
times, in scenario-steps per second (one RK4 step of one scenario, controller included):

- `jaxchair`: the sweep engine (`_sweep._Engine`: compiled, sharded over the local devices,
  vmapped), first-call compile time apart, warm-up excluded, median of several repeats;
- `numpy`: the plain-NumPy baseline of `_bench_numpy` (structure of arrays, vectorized over
  scenarios, the same equations, RK4 and zero-order hold);
- `scipy`: a per-scenario `scipy.integrate.solve_ivp` (RK45) loop on a small subset, one
  call per scenario per control interval with the torques held;
- `diffrax`: reported as skipped unless the package is importable.

Before anything is timed every implementation is checked against the library's own
`simulate` (vmapped, float64) on a few scenarios, one of which falls; one that disagrees is
marked `WRONG` and no number is reported for it. `run_bench` returns a JSON-serializable
dict (NaN written as None); `format_table` renders it.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import os
import platform
import re
import resource
import statistics
import sys
import time
import tracemalloc
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxchair.bench._numpy import simulate_numpy, solve_ivp_integrator
from jaxchair.bench._sweeps import cached_compile_seconds, grid_agreement, sweep_peak_rss
from jaxchair.sim._config import SimConfig
from jaxchair.sim._metrics import METRIC_NAMES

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
# the paper-like 20 s horizon). A repeat is as many calls as fill `min_repeat_s`. Real
# sweeps make calls of 20 s horizons; at batch 16384 calls of 1220 steps ran float32 at
# 5.1-5.2e7 scenario-steps/s against 4.1-5.0e7 for the 122 steps of 2e6 (float64 about the
# same), interleaved in one process (BENCHMARKS.md), so the short calls undersold float32.
ENGINE_TARGET_SCENARIO_STEPS = 20_000_000
MIN_STEPS, MAX_STEPS = 100, 20_000

FLOAT64_RTOL = 1e-9  # two float64 implementations of the same arithmetic
FLOAT32_RTOL = 1e-3  # a float32 run against the float64 reference
SCIPY_RTOL = 1e-5  # RK45 at rtol = atol = 1e-10 against fixed-step RK4
SCIPY_TOL = 1e-10  # solve_ivp's rtol and atol
SCIPY_CHECK_METRICS = (
    "fell",
    "max_abs_theta_b",
    "max_abs_theta_p",
    "peak_abs_tau_w",
    "peak_abs_tau_p",
    "peak_abs_power_w",
    "energy_w",
    "final_dtheta_w",
)
IMPLEMENTATIONS = ("jaxchair", "numpy", "scipy", "diffrax")
WRONG = "WRONG"

# The issue's targets (float64, at the largest batch: 16384 in the issue): what each says,
# its threshold, and whether a larger measurement is the better one.
TARGETS = {
    "jaxchair_vs_numpy": (">= 10x the NumPy baseline (float64, batch {batch})", 10, True),
    "jaxchair_vs_scipy": (
        ">= 1000x the scipy loop per scenario-step (float64, batch {batch})",
        1000,
        True,
    ),
    "float32_vs_float64": (">= 1.7x (jaxchair, batch {batch})", 1.7, True),
    "first_compile_s": ("<= 5 s (first compile in a fresh process, no cache)", 5, False),
    "cached_compile_s": ("<= 1 s (a compile again, from the persistent cache)", 1, False),
    "float32_verdicts": (">= 99.5 % same balanced verdict in float32, stability grid", 0.995, True),
    "sweep_peak_rss_gib": ("<= 2 GiB peak RSS of a 10^6-scenario sweep", 2, False),
}


def judge_target(name: str, measured: float | None, batch: int, **evidence: Any) -> dict:
    """A target's entry in the result: its text, threshold, the measurement and verdict."""
    text, threshold, larger_better = TARGETS[name]
    met = None
    if measured is not None:
        met = measured >= threshold if larger_better else measured <= threshold
    return {
        "target": text.format(batch=batch),
        "threshold": threshold,
        "measured": measured,
        "met": met,
        **evidence,
    }


# -- scenarios -------------------------------------------------------------------------


def bench_spec(n: int, steps: int, precision: str, seed: int = 0) -> Any:
    """The benchmark's `SweepSpec`: `n` random scenarios, a horizon of `steps` steps."""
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
        T=steps * DT,
        dt=DT,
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


# -- the reference and the agreement check -----------------------------------------------


@functools.lru_cache(maxsize=8)
def _reference_fn(n_steps: int) -> Callable[..., Any]:
    from jaxchair.control import get_controller
    from jaxchair.physics._registry import get_model
    from jaxchair.sim._loop import make_scenario, simulate

    model, controller = get_model(MODEL), get_controller(CONTROLLER)
    config = SimConfig(T=n_steps * DT, dt=DT)

    def one(theta_b0, delta_m_b):
        scenario = make_scenario(
            model, theta_b0=theta_b0, omega_d=OMEGA_D, delta_m_b=delta_m_b, dtype=jnp.float64
        )
        return simulate(model, controller, scenario, config=config, record=False).metrics

    return jax.jit(jax.vmap(one))


def reference_metrics(points: dict[str, np.ndarray], n_steps: int) -> dict[str, np.ndarray]:
    """Metrics of the library's `simulate(..., record=False)`, vmapped, in float64."""
    _enable_x64()
    m = _reference_fn(n_steps)(
        jnp.asarray(points["theta_b0"], jnp.float64), jnp.asarray(points["delta_m_b"], jnp.float64)
    )
    return {name: np.asarray(getattr(m, name)) for name in METRIC_NAMES}


def compare_metrics(
    candidate: dict[str, Any],
    reference: dict[str, Any],
    rtol: float,
    names: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Does `candidate` give `reference`'s metrics? A JSON-ready report.

    Booleans must be equal; floats must have the same NaN pattern and agree to `rtol`
    relative to the metric's scale, the largest |reference| value over the scenarios (so a
    metric near zero in one scenario is held to the others' precision, not to 0). `names`
    defaults to every metric both have. Returns `ok`, `rtol`, `n_scenarios`, the worst
    scaled error per float metric (`errors`), the mismatching boolean counts, the worst
    metric and a list of human-readable `failures`.
    """
    names = [n for n in (names or METRIC_NAMES) if n in candidate and n in reference]
    failures: list[str] = []
    errors: dict[str, float | None] = {}
    mismatches: dict[str, int] = {}
    n_scen = 0
    for name in names:
        c, r = np.asarray(candidate[name]), np.asarray(reference[name])
        n_scen = max(n_scen, r.size)
        if c.shape != r.shape:
            failures.append(f"{name}: shape {c.shape} != {r.shape}")
            continue
        if r.dtype == np.bool_ or c.dtype == np.bool_:
            bad = int(np.sum(c.astype(bool) != r.astype(bool)))
            mismatches[name] = bad
            if bad:
                failures.append(f"{name}: {bad} of {r.size} scenarios differ")
            continue
        c64, r64 = c.astype(np.float64), r.astype(np.float64)
        nan_c, nan_r = np.isnan(c64), np.isnan(r64)
        if np.any(nan_c != nan_r):
            failures.append(f"{name}: NaN pattern differs in {int(np.sum(nan_c != nan_r))}")
            errors[name] = None
            continue
        both = ~nan_r
        if not np.any(both):
            errors[name] = 0.0
            continue
        scale = float(np.max(np.abs(r64[both])))
        scale = scale if scale > 0 and math.isfinite(scale) else 1.0
        err = float(np.max(np.abs(c64[both] - r64[both]))) / scale
        errors[name] = err if math.isfinite(err) else None
        if not err <= rtol:
            failures.append(f"{name}: scaled error {err:.3g} > rtol {rtol:g}")
    finite = {k: v for k, v in errors.items() if v is not None}
    worst = max(finite, key=finite.get) if finite else None
    return {
        "ok": not failures,
        "rtol": rtol,
        "n_scenarios": int(n_scen),
        "metrics": list(names),
        "worst_metric": worst,
        "worst_scaled_error": finite.get(worst) if worst else None,
        "errors": errors,
        "bool_mismatches": mismatches,
        "failures": failures,
    }


# -- machine and memory ------------------------------------------------------------------


def _enable_x64() -> None:
    if not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)


def _cpu_model() -> str | None:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def machine_info() -> dict[str, Any]:
    """Platform, CPU, cores, versions, XLA flags and JAX devices, as plain data."""
    import jaxlib
    import scipy

    devices = jax.local_devices()
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        affinity = None
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "python": sys.version.split()[0],
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": affinity,
        "load_average_1_5_15": load,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "diffrax": _diffrax_version(),
        "XLA_FLAGS": os.environ.get("XLA_FLAGS"),
        "jax_devices": f"{len(devices)} x {devices[0].platform}",
        "jax_compilation_cache_dir": jax.config.jax_compilation_cache_dir,
    }


def _diffrax_version() -> str | None:
    if importlib.util.find_spec("diffrax") is None:
        return None
    import diffrax

    return getattr(diffrax, "__version__", "unknown")


def peak_rss_mib() -> float:
    """The process's peak resident set size so far (ru_maxrss), MiB."""
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kib / (1024 * 1024) if sys.platform == "darwin" else kib / 1024


# -- the engine ----------------------------------------------------------------------------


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
                k: jax.device_put(np.asarray(points[k], dtype=dtype), engine.sharding)
                for k in engine.spec.axes
            }
        except AttributeError:

            def run_public() -> None:
                engine.run(CONTROLLER, points)

            return run_public

        def call() -> None:
            jax.block_until_ready(fn(batch))

        return call


def _cost(engine: Any) -> dict[str, Any]:
    """XLA's cost and memory analysis of the engine's compiled batch, per scenario."""
    fn = engine.compile(CONTROLLER)
    n_dev = len(engine.devices)
    per_device = engine.chunk_size / n_dev
    steps = engine.spec.sim_config.n_steps
    out: dict[str, Any] = {"devices": n_dev, "steps": steps}
    try:
        cost = fn.cost_analysis()
        cost = cost[0] if isinstance(cost, (list, tuple)) else cost
        text = fn.as_text()
    except Exception as exc:  # noqa: BLE001 - analysis is best effort, never fatal
        out["error"] = repr(exc)
        return out
    trips = [int(t) for t in re.findall(r'"known_trip_count":\{"n":"(\d+)"\}', text)]
    main_trip = max(trips) if trips else None
    # XLA counts a while loop's body once, whatever its trip count; an unrolled scan holds
    # `steps / trip count` steps per body.
    steps_per_body = steps / main_trip if main_trip else 1.0
    flops = cost.get("flops")
    out.update(
        {
            "xla_flops_per_call_per_scenario": None if flops is None else flops / per_device,
            "xla_flops_per_scenario_step": None
            if flops is None
            else flops / per_device / steps_per_body,
            "xla_transcendentals_per_scenario_step": None
            if cost.get("transcendentals") is None
            else cost["transcendentals"] / per_device / steps_per_body,
            "loop_trip_count": main_trip,
            "steps_per_loop_body": steps_per_body,
            "hlo_sine_ops": len(re.findall(r"\bsine\(", text)),
            "hlo_cosine_ops": len(re.findall(r"\bcosine\(", text)),
        }
    )
    try:
        mem = fn.memory_analysis()
        out["xla_bytes"] = {
            "argument": int(mem.argument_size_in_bytes),
            "output": int(mem.output_size_in_bytes),
            "temp": int(mem.temp_size_in_bytes),
        }
    except Exception:  # noqa: BLE001
        out["xla_bytes"] = None
    return out


def isolated_step_flops(precision: str = "float64", batch: int = 8) -> dict[str, Any]:
    """XLA's count for exactly one closed-loop step (controller, RK4, metrics update) of
    the library's `closed_loop`, vmapped over `batch` scenarios: per scenario-step."""
    from jaxchair.control import get_controller
    from jaxchair.physics._registry import get_model
    from jaxchair.sim._loop import closed_loop, make_scenario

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
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    text = compiled.as_text()
    return {
        "xla_flops_per_scenario_step": cost.get("flops", float("nan")) / batch,
        "xla_transcendentals_per_scenario_step": cost.get("transcendentals", float("nan")) / batch,
        "hlo_sine_ops": len(re.findall(r"\bsine\(", text)),
        "hlo_cosine_ops": len(re.findall(r"\bcosine\(", text)),
    }


# -- timing ---------------------------------------------------------------------------------


def _time_repeats(call: Callable[[], None], repeats: int, calls_per_repeat: int) -> list[float]:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls_per_repeat):
            call()
        times.append(time.perf_counter() - start)
    return times


def _row(impl: str, dtype: str, batch: int, **fields: Any) -> dict[str, Any]:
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


# -- the benchmark ----------------------------------------------------------------------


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
    - `implementations`: which of `jaxchair`, `numpy`, `scipy`, `diffrax` to run.
    - `numpy_plant`: plant parameter overrides for the NumPy and scipy runs only: a
      deliberately wrong implementation, to see the agreement check refuse it.
    - `grid`: (θ_b0 count, Δm_b count, T) of the stability grid swept in float64 and
      float32 to compare `balanced` verdicts (`_bench_sweeps.grid_agreement`); None skips.
    - `memory_sweep`: (scenarios, T) of a QSMC sweep run in a fresh process for its peak
      RSS (`_bench_sweeps.sweep_peak_rss`); None skips.
    - `log`: progress messages go here (e.g. `print` to stderr); default silent.

    float64 needs `jax_enable_x64`; it is switched on here. Returns `settings`, `machine`,
    `checks` (one report per implementation and dtype), `results` (one row per
    implementation, dtype and batch: `status` `ok` / `WRONG` / `skipped`, `steps_per_s`,
    `vs_numpy`, `vs_scipy`, compile seconds, memory), `ratios`, `flops`, `memory`,
    `targets` and `total_s`.
    """
    started = time.perf_counter()
    _enable_x64()
    say = log or (lambda _msg: None)
    if quick:
        repeats = 2
        min_repeat_s = min(min_repeat_s, 0.05)
        batch_sizes, T = (4,), 0.3  # the check's engine is reused for the timing
        check, scipy_check, scipy_subset = (4, 0.3), (1, 0.02), (1, 0.01)
        grid = (11, 7, 5.0) if grid else None
        memory_sweep = (2000, 0.01) if memory_sweep else None
    batch_sizes = tuple(int(b) for b in batch_sizes)
    dtypes = tuple(dtypes)
    unknown = set(dtypes) - {"float64", "float32"}
    if unknown or not dtypes:
        raise ValueError(f"run_bench: dtypes must be float64 and/or float32, got {dtypes}")
    if any(b < 1 for b in batch_sizes) or not batch_sizes:
        raise ValueError(f"run_bench: batch sizes must be >= 1, got {batch_sizes}")
    unknown_impl = set(implementations) - set(IMPLEMENTATIONS)
    if unknown_impl:
        raise ValueError(f"run_bench: unknown implementation(s) {sorted(unknown_impl)}")
    np_dtype = {"float64": np.float64, "float32": np.float32}
    memory: dict[str, float] = {"start": peak_rss_mib()}
    machine = machine_info()
    runner = _EngineRunner(seed)
    numpy_kw = {"plant": numpy_plant} if numpy_plant else {}

    # -- 1. agreement, before any timing --------------------------------------------------
    n_check, t_check = check
    check_steps = steps_for_batch(1, t_check)
    cpoints = check_points(n_check, seed)
    say(f"checking on {n_check} scenarios x {t_check} s (one falls) against jaxchair.simulate")
    reference = reference_metrics(cpoints, check_steps)
    reference_falls = int(np.sum(reference["fell"]))
    checks: dict[str, dict[str, Any]] = {}
    for dtype in dtypes:
        rtol = FLOAT64_RTOL if dtype == "float64" else FLOAT32_RTOL
        if "jaxchair" in implementations:
            got = runner.metrics(dtype, cpoints, check_steps)
            checks[f"jaxchair/{dtype}"] = compare_metrics(got, reference, rtol)
        if "numpy" in implementations:
            got = simulate_numpy(
                cpoints["theta_b0"].astype(np_dtype[dtype]),
                cpoints["delta_m_b"].astype(np_dtype[dtype]),
                OMEGA_D,
                config=SimConfig(T=check_steps * DT, dt=DT),
                **numpy_kw,
            )
            report = compare_metrics(got, reference, rtol)
            if not all(v.dtype in (np.bool_, np_dtype[dtype]) for v in got.values()):
                report["ok"] = False
                report["failures"].append(f"numpy baseline did not compute in {dtype}")
            checks[f"numpy/{dtype}"] = report
    if "scipy" in implementations:
        n_sc, t_sc = scipy_check
        sc_steps = steps_for_batch(1, t_sc)
        sc_points = {k: v[:n_sc] for k, v in cpoints.items()}
        got = simulate_numpy(
            sc_points["theta_b0"],
            sc_points["delta_m_b"],
            OMEGA_D,
            config=SimConfig(T=sc_steps * DT, dt=DT),
            integrator=solve_ivp_integrator(SCIPY_TOL, SCIPY_TOL),
            **numpy_kw,
        )
        checks["scipy/float64"] = compare_metrics(
            got, reference_metrics(sc_points, sc_steps), SCIPY_RTOL, SCIPY_CHECK_METRICS
        )
        checks["scipy/float64"]["scenarios_s"] = [n_sc, t_sc]
    for key, report in checks.items():
        report["reference_falls"] = reference_falls if key.split("/")[0] != "scipy" else None
        state = "ok" if report["ok"] else f"{WRONG}: " + "; ".join(report["failures"][:3])
        say(f"  {key}: {state} (worst scaled error {report['worst_scaled_error']})")
    memory["after_checks"] = peak_rss_mib()

    def ok(impl: str, dtype: str) -> bool:
        return checks.get(f"{impl}/{dtype}", {"ok": False})["ok"]

    points = bench_points(max(batch_sizes), seed)
    rows: list[dict[str, Any]] = []

    # -- 2. scipy loop ---------------------------------------------------------------------
    scipy_rate = None
    if "scipy" in implementations:
        n_sc, t_sc = scipy_subset
        sc_steps = steps_for_batch(1, t_sc)
        if not ok("scipy", "float64"):
            rows.append(_row("scipy", "float64", n_sc, status=WRONG))
        else:
            th, dm = points["theta_b0"][:n_sc], points["delta_m_b"][:n_sc]
            config = SimConfig(T=sc_steps * DT, dt=DT)

            def run_sc() -> None:
                simulate_numpy(
                    th,
                    dm,
                    OMEGA_D,
                    config=config,
                    integrator=solve_ivp_integrator(SCIPY_TOL, SCIPY_TOL),
                )

            run_sc()  # warm-up
            sc_repeats = max(1, min(3, repeats))
            times = _time_repeats(run_sc, sc_repeats, 1)
            median, best, scipy_rate = _rate(n_sc, sc_steps, 1, times)
            rows.append(
                _row(
                    "scipy",
                    "float64",
                    n_sc,
                    steps=sc_steps,
                    calls_per_repeat=1,
                    repeats=sc_repeats,
                    median_s=median,
                    min_s=best,
                    steps_per_s=scipy_rate,
                    peak_rss_mib=peak_rss_mib(),
                    note=f"solve_ivp RK45 rtol=atol={SCIPY_TOL:g}, one call per scenario "
                    "per 1 ms control interval",
                )
            )
            say(f"scipy    float64 batch {n_sc:>6}: {scipy_rate:.3g} scenario-steps/s")
        memory["after_scipy"] = peak_rss_mib()

    # -- 3. diffrax (optional) -------------------------------------------------------------
    if "diffrax" in implementations:
        reason = (
            "diffrax is not installed"
            if machine["diffrax"] is None
            else "diffrax is installed but this harness has no diffrax run yet"
        )
        rows.append(_row("diffrax", "float64", None, status="skipped", note=reason))

    # -- 4. NumPy and the engine, repeats interleaved per batch ----------------------------
    # One repeat of each (implementation, dtype) in turn, then the next round: a slow spell
    # on a shared machine then hits both sides of every ratio at that batch alike (engine
    # against NumPy, float32 against float64). Warm-ups and calibrations come first.

    def prepare_numpy(dtype: str, batch: int) -> tuple[Callable[[], None], Callable]:
        th = points["theta_b0"][:batch].astype(np_dtype[dtype])
        dm = points["delta_m_b"][:batch].astype(np_dtype[dtype])

        def run_np(steps: int) -> None:
            simulate_numpy(th, dm, OMEGA_D, config=SimConfig(T=steps * DT, dt=DT))

        tracemalloc.start()
        run_np(3)  # also the warm-up
        traced_peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        calib = 5 if batch > 1024 else 50
        t0 = time.perf_counter()
        run_np(calib)
        per_step = (time.perf_counter() - t0) / calib
        steps = int(min(MAX_STEPS, max(10, math.ceil(min_repeat_s / per_step))))

        def finish(times: list[float]) -> dict[str, Any]:
            timing = _timing_fields(batch, steps, 1, times)
            say(f"numpy    {dtype} batch {batch:>6}: {timing['steps_per_s']:.3g} scenario-steps/s")
            return _row(
                "numpy",
                dtype,
                batch,
                steps=steps,
                calls_per_repeat=1,
                repeats=len(times),
                **timing,
                tracemalloc_peak_mib=traced_peak,
                peak_rss_mib=peak_rss_mib(),
            )

        return lambda: run_np(steps), finish

    costs: dict[str, dict[str, Any]] = {}

    def prepare_engine(dtype: str, batch: int) -> tuple[Callable[[], None], Callable]:
        steps = steps_for_batch(batch, T)
        engine = runner.engine(dtype, batch, steps)
        call = runner.timed_call(engine, {k: v[:batch] for k, v in points.items()})
        # Warm-up, excluded: calls for at least `min_repeat_s` (the first calls of a new
        # batch shape measured up to ~20 % slower than later ones); the last one sets how
        # many calls fill a repeat.
        warm_start = time.perf_counter()
        while True:
            t0 = time.perf_counter()
            call()
            warm = time.perf_counter() - t0
            if t0 - warm_start >= min_repeat_s:
                break
        calls = max(1, math.ceil(min_repeat_s / max(warm, 1e-9)))

        def repeat() -> None:
            for _ in range(calls):
                call()

        def finish(times: list[float]) -> dict[str, Any]:
            timing = _timing_fields(batch, steps, calls, times)
            cost = _cost(engine)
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

    preparers = {"numpy": prepare_numpy, "jaxchair": prepare_engine}
    for batch in batch_sizes:
        prepared = {}
        for dtype in dtypes:
            for impl, prepare in preparers.items():
                if impl not in implementations:
                    continue
                if ok(impl, dtype):
                    prepared[impl, dtype] = prepare(dtype, batch)
                else:
                    rows.append(_row(impl, dtype, batch, status=WRONG))
        times: dict[tuple[str, str], list[float]] = {key: [] for key in prepared}
        for _ in range(repeats):
            for key, (repeat, _finish) in prepared.items():
                start = time.perf_counter()
                repeat()
                times[key].append(time.perf_counter() - start)
        for key, (_repeat, finish) in prepared.items():
            rows.append(finish(times[key]))
    # -- 5. sweep-level measurements --------------------------------------------------------
    big = max(batch_sizes)
    sweeps: dict[str, Any] = {"cached_compile_s": None, "grid": None, "memory": None}
    if "jaxchair" in implementations and ok("jaxchair", dtypes[0]):
        spec = bench_spec(big, steps_for_batch(big, T), dtypes[0], seed)
        sweeps["cached_compile_s"] = cached_compile_seconds(spec, CONTROLLER)
        say(f"jaxchair cached compile: {sweeps['cached_compile_s']} s")
        if grid is not None:
            say(f"stability grid {grid[0]} x {grid[1]}, T = {grid[2]} s, float64 and float32 ...")
            sweeps["grid"] = grid_agreement(grid[:2], grid[2])
            g = sweeps["grid"]
            say(f"  {g['differ']} of {g['scenarios']} balanced verdicts differ")
        if memory_sweep is not None:
            say(f"{memory_sweep[0]}-scenario sweep in a fresh process ...")
            sweeps["memory"] = sweep_peak_rss(*memory_sweep)
            say(f"  peak RSS {sweeps['memory']['peak_rss_mib']:.0f} MiB")

    order = {name: i for i, name in enumerate(("jaxchair", "numpy", "scipy", "diffrax"))}
    rank = {d: i for i, d in enumerate(dtypes)}
    rows.sort(key=lambda r: (order[r["impl"]], rank.get(r["dtype"], -1), r["batch"] or 0))

    # -- 6. ratios, FLOPs, targets -----------------------------------------------------------
    by_key = {(r["impl"], r["dtype"], r["batch"]): r for r in rows}
    ratios: dict[str, Any] = {"jaxchair_vs_numpy": [], "jaxchair_vs_scipy": []}
    for r in rows:
        if r["impl"] != "jaxchair" or r["steps_per_s"] is None:
            continue
        base = by_key.get(("numpy", r["dtype"], r["batch"]))
        if base and base["steps_per_s"]:
            r["vs_numpy"] = r["steps_per_s"] / base["steps_per_s"]
            ratios["jaxchair_vs_numpy"].append(
                {
                    "dtype": r["dtype"],
                    "batch": r["batch"],
                    "ratio": r["vs_numpy"],
                    "paired": paired_ratio(r, base),
                }
            )
        if scipy_rate:
            r["vs_scipy"] = r["steps_per_s"] / scipy_rate
            ratios["jaxchair_vs_scipy"].append(
                {"dtype": r["dtype"], "batch": r["batch"], "ratio": r["vs_scipy"]}
            )
    for r in rows:
        if r["impl"] == "numpy" and r["steps_per_s"] and scipy_rate:
            r["vs_scipy"] = r["steps_per_s"] / scipy_rate
    f64, f32 = by_key.get(("jaxchair", "float64", big)), by_key.get(("jaxchair", "float32", big))
    f32_ratio = (
        f32["steps_per_s"] / f64["steps_per_s"]
        if f64 and f32 and f64["steps_per_s"] and f32["steps_per_s"]
        else None
    )
    f32_paired = paired_ratio(f32, f64) if f64 and f32 else None
    ratios["float32_vs_float64"] = {"batch": big, "ratio": f32_ratio, "paired": f32_paired}

    flops: dict[str, Any] = {"engine": costs}
    if "jaxchair" in implementations:
        try:
            flops["isolated_step"] = isolated_step_flops(dtypes[0])
        except Exception as exc:  # noqa: BLE001 - analysis is best effort
            flops["isolated_step"] = {"error": repr(exc)}
        main = costs.get(f"float64/{big}") or costs.get(f"{dtypes[0]}/{big}") or {}
        per_step = main.get("xla_flops_per_scenario_step")
        rate = (f64 or f32 or {}).get("steps_per_s")
        flops["per_scenario_step"] = per_step
        # Evidence for "XLA counts the loop body once": the same count per call whatever
        # the number of steps.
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
        flops["note"] = (
            "`per_scenario_step`: XLA cost_analysis of the engine's compiled batch, per "
            "device, divided by the scenarios per device and by the RK4 steps per while-loop "
            "body. XLA counts a loop body once whatever its trip count, and a blocked chunk "
            "(lax.map over blocks) nests the step loop in a second loop, so this undercounts "
            "by the blocks per device. `isolated_step` compiles exactly one step of the "
            "library's closed_loop (controller + RK4 + metrics update); `achieved_gflop_s` "
            "is that count times the engine's float64 rate at the largest batch."
        )

    f64_row = f64 or {}
    np64 = by_key.get(("numpy", "float64", big))
    g, mem = sweeps["grid"], sweeps["memory"]
    targets = {
        "jaxchair_vs_numpy": judge_target(
            "jaxchair_vs_numpy",
            f64_row.get("vs_numpy"),
            big,
            paired=paired_ratio(f64, np64) if f64 and np64 else None,
            spread={"jaxchair": repeat_spread(f64), "numpy": repeat_spread(np64)},
        ),
        "jaxchair_vs_scipy": judge_target("jaxchair_vs_scipy", f64_row.get("vs_scipy"), big),
        "float32_vs_float64": judge_target(
            "float32_vs_float64",
            f32_ratio,
            big,
            paired=f32_paired,
            spread={"float32": repeat_spread(f32), "float64": repeat_spread(f64)},
        ),
        "first_compile_s": judge_target(
            "first_compile_s",
            mem and mem["cold_compile_s"],
            big,
            in_this_process=runner.first_compile_s,
        ),
        "cached_compile_s": judge_target("cached_compile_s", sweeps["cached_compile_s"], big),
    }
    targets["float32_verdicts"] = judge_target("float32_verdicts", g and g["agree_fraction"], big)
    if g:
        targets["float32_verdicts"]["target"] += f" {g['grid'][0]} x {g['grid'][1]}"
    targets["sweep_peak_rss_gib"] = judge_target(
        "sweep_peak_rss_gib", mem and mem["peak_rss_mib"] / 1024, big
    )
    if mem and mem["samples"] != 1_000_000:
        targets["sweep_peak_rss_gib"]["target"] += f" (here {mem['samples']} scenarios)"
    memory["end"] = peak_rss_mib()
    machine["load_average_end"] = _loadavg()

    result = {
        "schema": "jaxchair-bench/1",
        "settings": {
            "model": MODEL,
            "controller": CONTROLLER,
            "mode": "metrics-only",
            "unit": "scenario-steps/s (one RK4 step of one scenario, controller included)",
            "scenarios": {
                "theta_b0": ["uniform", *THETA_B0_RANGE],
                "delta_m_b": ["uniform", *DELTA_M_B_RANGE],
                "omega_d": OMEGA_D,
                "seed": seed,
            },
            "dt": DT,
            "batch_sizes": list(batch_sizes),
            "T": T,
            "dtypes": list(dtypes),
            "repeats": repeats,
            "min_repeat_s": min_repeat_s,
            "check": {"scenarios": check[0], "T": check[1], "falling": FALLING_SCENARIO},
            "scipy_check": {"scenarios": scipy_check[0], "T": scipy_check[1]},
            "scipy_subset": {"scenarios": scipy_subset[0], "T": scipy_subset[1]},
            "tolerances": {
                "float64": FLOAT64_RTOL,
                "float32": FLOAT32_RTOL,
                "scipy": SCIPY_RTOL,
                "scipy_solve_ivp_rtol_atol": SCIPY_TOL,
            },
            "implementations": list(implementations),
            "numpy_plant": numpy_plant,
            "grid": None if grid is None else {"counts": list(grid[:2]), "T": grid[2]},
            "memory_sweep": None
            if memory_sweep is None
            else {"samples": memory_sweep[0], "T": memory_sweep[1]},
            "quick": quick,
        },
        "machine": machine,
        "checks": checks,
        "results": rows,
        "ratios": ratios,
        "flops": flops,
        "memory": {
            "ru_maxrss_mib": memory,
            "note": "ru_maxrss is the process's high-water mark; phases run in the order "
            "checks, scipy, then numpy and jaxchair of both dtypes interleaved per batch. tracemalloc_peak_mib (numpy rows) is what NumPy "
            "allocated during a 3-step run; xla_temp_mib (jaxchair rows) is XLA's temp buffer "
            "per device.",
        },
        "sweeps": sweeps,
        "targets": targets,
        "total_s": time.perf_counter() - started,
    }
    return to_json_ready(result)


def _loadavg() -> list[float] | None:
    try:
        return list(os.getloadavg())
    except OSError:
        return None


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


# -- the table ------------------------------------------------------------------------------


def _fmt(value: Any, spec: str, width: int) -> str:
    if value is None:
        return "-".rjust(width)
    return format(value, spec).rjust(width)


# Repeats further apart than this say the machine itself moved during the run.
NOISY_SPREAD = 0.15


def target_evidence(target: dict[str, Any]) -> list[str]:
    """Lines under a target: the round-by-round ratio, how far the repeats moved, and for a
    target not met, what that says about why."""
    lines = []
    paired, spread = target.get("paired"), target.get("spread") or {}
    if paired:
        lines.append(
            f"paired by round: median {paired['median']:.3g}, "
            f"range {paired['min']:.3g}-{paired['max']:.3g}"
        )
    spreads = {k: v for k, v in spread.items() if v is not None}
    if spreads:
        lines.append(
            "repeats' slowest/fastest - 1: "
            + ", ".join(f"{k} {100 * v:.0f} %" for k, v in spreads.items())
        )
    threshold, measured = target.get("threshold"), target.get("measured")
    if target.get("met") is False and threshold and measured:
        gap = threshold / measured - 1
        moved = max(spreads.values(), default=None)
        if paired and paired["median"] >= threshold:
            lines.append(
                "why: round by round, each ratio taken under one machine state, the median "
                "meets the target; the ratio of medians pairs repeats from different rounds"
            )
        elif moved is not None and moved > max(gap, NOISY_SPREAD):
            lines.append(
                f"why: undecided: the repeats moved by {100 * moved:.0f} %, more than the "
                f"{100 * gap:.0f} % gap, so this run cannot tell the machine's noise from "
                "a real shortfall; rerun when quiet, and see BENCHMARKS.md ('Why the "
                "ratios move so much')"
            )
        elif moved is not None:
            lines.append(
                f"why: {100 * gap:.0f} % short, more than the repeats moved "
                f"({100 * moved:.0f} %): the engine's speed on this machine; see "
                "BENCHMARKS.md for what limits it"
            )
    return lines


def format_table(result: dict[str, Any]) -> str:
    """The benchmark as a fixed-width text table, with machine, checks, FLOPs and targets."""
    m = result["machine"]
    s = result["settings"]
    lines = [
        f"jaxchair bench: {s['model']} + {s['controller']}, {s['mode']}, dt = {s['dt']} s, "
        f"unit: {s['unit']}",
        f"machine: {m['cpu_model']} ({m['cpu_count']} cores, {m['cpus_usable']} usable), "
        f"{m['platform']}, load {m['load_average_1_5_15']} -> {m.get('load_average_end')}",
        f"versions: jax {m['jax']}, jaxlib {m['jaxlib']}, numpy {m['numpy']}, "
        f"scipy {m['scipy']}, python {m['python']}; XLA_FLAGS={m['XLA_FLAGS']!r}; "
        f"devices {m['jax_devices']}",
        "",
        f"{'impl':<9} {'dtype':<8} {'batch':>6} {'steps':>6} {'scen-steps/s':>13} "
        f"{'vs numpy':>9} {'vs scipy':>9} {'median s':>9} {'compile s':>9} {'dev':>3} "
        f"{'RSS MiB':>8} {'mem MiB':>8}",
    ]
    lines.append("-" * len(lines[-1]))
    for r in result["results"]:
        if r["status"] != "ok":
            rate = r["status"].rjust(13)
        else:
            rate = _fmt(r["steps_per_s"], ".4g", 13)
        mem = r["tracemalloc_peak_mib"] if r["impl"] == "numpy" else r["xla_temp_mib"]
        lines.append(
            f"{r['impl']:<9} {r['dtype']:<8} {_fmt(r['batch'], 'd', 6)} "
            f"{_fmt(r['steps'], 'd', 6)} {rate} "
            f"{_fmt(r['vs_numpy'], '.3g', 8)}{'x' if r['vs_numpy'] is not None else ' '} "
            f"{_fmt(r['vs_scipy'], '.4g', 8)}{'x' if r['vs_scipy'] is not None else ' '} "
            f"{_fmt(r['median_s'], '.3f', 9)} {_fmt(r['compile_s'], '.2f', 9)} "
            f"{_fmt(r['devices'], 'd', 3)} {_fmt(r['peak_rss_mib'], '.0f', 8)} "
            f"{_fmt(mem, '.2f', 8)}"
            + (f"  ({r['note']})" if r["note"] and r["status"] != "ok" else "")
        )
    lines += [
        "",
        "mem MiB: numpy = tracemalloc peak of a 3-step run; jaxchair = XLA temp buffers per "
        "device. RSS MiB: process ru_maxrss so far (checks, scipy, then numpy and jaxchair interleaved).",
        "",
        "checks (before timing, against jaxchair.simulate float64; last scenario falls):",
    ]
    for key, c in result["checks"].items():
        verdict = "ok" if c["ok"] else WRONG
        lines.append(
            f"  {key:<16} {verdict:<5} worst scaled error {_fmt(c['worst_scaled_error'], '.2e', 9)}"
            f" ({c['worst_metric']}) <= rtol {c['rtol']:g} on {c['n_scenarios']} scenarios"
            + ("" if c["ok"] else ": " + "; ".join(c["failures"][:3]))
        )
    fl = result.get("flops") or {}
    if fl.get("per_scenario_step") is not None:
        iso = fl.get("isolated_step") or {}
        lines += [
            "",
            "XLA FLOPs per scenario-step, one isolated closed_loop step: "
            f"{_fmt(iso.get('xla_flops_per_scenario_step'), '.0f', 1)}; achieved "
            f"{_fmt(fl.get('achieved_gflop_s'), '.2f', 1)} GFLOP/s at the float64 rate "
            f"(the engine's own count at batch {max(s['batch_sizes'])}, "
            f"{fl['per_scenario_step']:.0f}, sees each loop body once)",
        ]
    sw = result.get("sweeps") or {}
    if sw.get("grid"):
        g = sw["grid"]
        lines += [
            "",
            f"stability grid {g['grid'][0]} x {g['grid'][1]} x {len(g['controllers'])} "
            f"controllers, T = {g['T']:g} s: {g['differ']} of {g['scenarios']} balanced "
            f"verdicts differ in float32 ({g['differ_by_controller']}); compute "
            f"{g['compute_s']['float64']:.1f} s float64, {g['compute_s']['float32']:.1f} s "
            f"float32 ({g['float32_vs_float64_speed']:.2f}x)",
        ]
    if sw.get("memory"):
        m = sw["memory"]
        lines.append(
            f"{m['samples']}-scenario sweep (QSMC, T = {m['T']:g} s, chunks of "
            f"{m['chunk_size']}) in a fresh process: peak RSS {m['peak_rss_mib']:.0f} MiB, "
            f"{m['wall_s']:.1f} s, of which compile {m['cold_compile_s']:.2f} s (cold)"
        )
    ratio = result["ratios"]["float32_vs_float64"]
    lines += [
        "",
        f"float32 / float64 (jaxchair, batch {ratio['batch']}): "
        + ("-" if ratio["ratio"] is None else f"{ratio['ratio']:.2f}x"),
        "",
        "targets:"
        + (
            f" (a --quick smoke run: judged at batch {ratio['batch']}, not the issue's 16384)"
            if s.get("quick")
            else ""
        ),
    ]
    for name, t in result["targets"].items():
        met = {True: "met", False: "NOT met", None: "not measured"}[t["met"]]
        lines.append(
            f"  {name:<20} {t['target']:<66} measured {_fmt(t['measured'], '.4g', 8)}  {met}"
        )
        lines += [f"  {'':<20} {line}" for line in target_evidence(t)]
    lines.append(f"\ntotal {result['total_s']:.1f} s")
    return "\n".join(lines)
