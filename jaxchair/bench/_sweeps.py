"""The benchmark's sweep-level measurements: what a user's real sweeps cost and whether
float32 changes their science (`measure_sweeps` runs those the settings ask for).

- `grid_agreement`: the stability grid of `experiments/stability_grid.toml` (121 × 71,
  T = 20 s, both controllers) swept in float64 and in float32: how many `balanced`
  verdicts differ, and each precision's compute seconds.
- `time_to_map`: the same grid per controller, wall time to the map with early exit off
  and on, in float32 and with `precision = "auto"`, against numba computing every step.
- `cached_compile_seconds`: the engine's compile again after `jax.clear_caches()`, so
  that only JAX's persistent compilation cache can spare the work (what a second CLI call
  sees).
- `sweep_peak_rss`: a large Monte Carlo sweep in a fresh process, and that process's
  peak resident memory and cold compile seconds.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from jaxchair.bench._machine import peak_rss_mib
from jaxchair.bench._scenarios import CONTROLLER, bench_spec, steps_for_batch

if TYPE_CHECKING:
    from jaxchair.bench._settings import BenchSettings

# experiments/stability_grid.toml, repeated here because the bench runs from an installed
# package, which has no experiments folder (tests/bench/test_bench.py checks the two agree).
GRID_THETA_B0 = (-0.6, 0.6)
GRID_DELTA_M_B = (-30.0, 40.0)
GRID_OMEGA_D = 10.0
GRID_CONTROLLERS = ("hsmc", "qsmc")


def measure_sweeps(s: BenchSettings, engine_ok: bool, say: Callable[[str], None]) -> dict[str, Any]:
    """bench.json's `sweeps` for the settings `s`: the cached compile of the largest batch's
    engine, then the `grid` and the `memory_sweep` unless None; each None if not run, and
    none is run unless the engine runs and passed its check (`engine_ok`)."""
    sweeps: dict[str, Any] = {
        "cached_compile_s": None,
        "grid": None,
        "time_to_map": None,
        "memory": None,
    }
    if not engine_ok:
        return sweeps
    big = s.largest_batch
    spec = bench_spec(big, steps_for_batch(big, s.T), s.dtypes[0], s.seed)
    sweeps["cached_compile_s"] = cached_compile_seconds(spec, CONTROLLER)
    say(f"jaxchair cached compile: {sweeps['cached_compile_s']} s")
    if s.grid is not None:
        counts, T = s.grid[:2], s.grid[2]
        say(f"stability grid {counts[0]} x {counts[1]}, T = {T} s, float64 and float32 ...")
        sweeps["grid"] = g = grid_agreement(counts, T)
        say(f"  {g['differ']} of {g['scenarios']} balanced verdicts differ")
        say("time to the map, early exit off and on, float32, auto, numba ...")
        sweeps["time_to_map"] = time_to_map(counts, T)
    if s.memory_sweep is not None:
        say(f"{s.memory_sweep[0]}-scenario sweep in a fresh process ...")
        sweeps["memory"] = sweep_peak_rss(*s.memory_sweep)
        say(f"  peak RSS {sweeps['memory']['peak_rss_mib']:.0f} MiB")
    return sweeps


def grid_spec(counts: tuple[int, int], T: float, precision: str) -> Any:
    """The stability grid's `SweepSpec` with `counts` = (θ_b0 values, Δm_b values)."""
    from jaxchair.sim import SimConfig
    from jaxchair.studies.spec import GridAxis, SweepSpec

    return SweepSpec(
        controllers=GRID_CONTROLLERS,
        grid=(
            GridAxis("theta_b0", *GRID_THETA_B0, counts[0]),
            GridAxis("delta_m_b", *GRID_DELTA_M_B, counts[1]),
        ),
        fixed={"omega_d": GRID_OMEGA_D},
        config=SimConfig(T=T),
        precision=precision,
    )


def grid_agreement(counts: tuple[int, int] = (121, 71), T: float = 20.0) -> dict[str, Any]:
    """Sweep the stability grid in float64 and float32; compare the `balanced` verdicts.

    Arguments:
    - `counts`: grid points along θ_b0 and Δm_b (the issue's 121 × 71 by default).
    - `T`: horizon, seconds.

    Returns `scenarios` (grid points × controllers), `differ` (verdicts that differ),
    `agree_fraction`, `differ_by_controller`, and per precision `compute_s` and
    `compile_s`, plus `float32_vs_float64_speed` (compute seconds, float64 over float32):
    the precision ratio under a real sweep's long calls.
    """
    from jaxchair.studies.sweep import run_sweep

    verdicts, compute, compile_s = {}, {}, {}
    for precision in ("float64", "float32"):
        ds = run_sweep(grid_spec(counts, T, precision), progress=False)
        verdicts[precision] = np.asarray(ds["balanced"].values, dtype=bool)
        compute[precision] = float(ds.attrs["compute_seconds"])
        compile_s[precision] = float(ds.attrs["compile_seconds"])
    differ = verdicts["float64"] != verdicts["float32"]
    return {
        "grid": list(counts),
        "T": T,
        "controllers": list(GRID_CONTROLLERS),
        "scenarios": int(differ.size),
        "differ": int(differ.sum()),
        "agree_fraction": float(1.0 - differ.mean()),
        "differ_by_controller": {c: int(differ[i].sum()) for i, c in enumerate(GRID_CONTROLLERS)},
        "balanced_float64": int(verdicts["float64"].sum()),
        "compute_s": compute,
        "compile_s": compile_s,
        "float32_vs_float64_speed": compute["float64"] / compute["float32"],
    }


MAP_MODES = (
    ("float64", "horizon"),
    ("float64", "fall"),
    ("float32", "fall"),
    ("auto", "fall"),
)
"""The time-to-map rows: (precision, stop_at); early exit off, then on, then float32 and
float32 with float64 confirmation."""


def time_to_map(counts: tuple[int, int] = (121, 71), T: float = 20.0) -> dict[str, Any]:
    """Wall seconds (compile included) to the stability map, per controller and mode
    (`MAP_MODES`), against numba computing every step of the same scenarios in float64.

    Returns, by controller, rows of `precision`, `stop_at`, `wall_s`, `compile_s`,
    `lane_steps` (steps integrated, against `full_steps`), `confirmed` (auto's float64
    re-runs) and `verdicts_differ` (of the four verdicts, against the float64 full-horizon
    map); numba's row where it is installed, else a `skipped` note.
    """
    from jaxchair.bench._peers import PEERS
    from jaxchair.sim import METRIC_FLAG_MEANINGS
    from jaxchair.studies.sweep import run_sweep

    out: dict[str, Any] = {"grid": list(counts), "T": T, "controllers": {}}
    verdicts = tuple(METRIC_FLAG_MEANINGS)  # every boolean metric
    for controller in GRID_CONTROLLERS:
        rows, reference = [], None
        for precision, stop_at in MAP_MODES:
            spec = dataclasses.replace(
                grid_spec(counts, T, precision), controllers=(controller,), stop_at=stop_at
            )
            started = time.perf_counter()
            ds = run_sweep(spec, progress=False)
            wall = time.perf_counter() - started
            got = {v: np.asarray(ds[v].values) for v in verdicts}
            reference = reference or got
            rows.append(
                {
                    "impl": "jaxchair",
                    "precision": precision,
                    "stop_at": stop_at,
                    "wall_s": wall,
                    "compile_s": float(ds.attrs["compile_seconds"]),
                    "lane_steps": int(ds.attrs["lane_steps_last_session"])
                    + int(ds.attrs.get("float64_lane_steps_last_session", 0)),
                    "full_steps": spec.n_points * spec.config.n_steps,
                    "confirmed": int(ds["confirmed_float64"].values.sum())
                    if "confirmed_float64" in ds
                    else 0,
                    "verdicts_differ": int(sum((got[v] != reference[v]).sum() for v in verdicts)),
                }
            )
        rows.append(_numba_map(controller, counts, T, reference, PEERS))
        out["controllers"][controller] = rows
    return out


def _numba_map(
    controller: str, counts: tuple[int, int], T: float, reference: dict, peers: Any
) -> dict[str, Any]:
    """numba's time-to-map row (every step, float64), or a skipped note."""
    from jaxchair.bench._peers import SKIP_NOTE
    from jaxchair.sim import SimConfig

    if peers["numba"].version() is None:
        return {"impl": "numba", "status": SKIP_NOTE}
    numba_runner = peers["numba"].load_runner()

    spec = grid_spec(counts, T, "float64")
    theta = np.repeat(spec.grid[0].values(), counts[1])
    mass = np.tile(spec.grid[1].values(), counts[0])
    started = time.perf_counter()
    run, threads = numba_runner(
        theta, mass, GRID_OMEGA_D, controller=controller, config=SimConfig(T=T)
    )
    metrics = run(spec.config.n_steps)
    wall = time.perf_counter() - started
    shape = reference["fell"].shape
    differ = sum(
        int((np.asarray(metrics[v]).reshape(shape) != reference[v]).sum()) for v in reference
    )
    return {
        "impl": "numba",
        "precision": "float64",
        "stop_at": "horizon",
        "wall_s": wall,
        "threads": threads,
        "full_steps": spec.n_points * spec.config.n_steps,
        "verdicts_differ": differ,
    }


def cached_compile_seconds(spec: Any, controller: str) -> float | None:
    """The engine's compile seconds for `spec` after `jax.clear_caches()`: what a repeated
    CLI call pays with the persistent cache. None when no persistent cache is configured
    (then the number would only be a second cold compile)."""
    import jax

    from jaxchair.studies.engine import Engine

    if not jax.config.jax_compilation_cache_dir or not jax.config.jax_enable_compilation_cache:
        return None
    seconds = None
    for _ in range(2):  # the first fills the cache should this run's compiles have skipped it
        jax.clear_caches()
        engine = Engine(spec, chunk_size=spec.chunk_size, devices=jax.local_devices())
        engine.prepare(controller)  # the program a sweep of `spec` runs (early exit's)
        seconds = float(engine.compile_seconds[controller])
    return seconds


_CHILD = """
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_enable_compilation_cache", False)  # its compile is timed cold
from jaxchair.bench._sweeps import _memory_child
print(json.dumps(_memory_child(int(sys.argv[1]), float(sys.argv[2]))))
"""


def _memory_child(samples: int, T: float) -> dict[str, Any]:
    """In the child process: run the sweep, report its peak RSS (MiB) and seconds."""
    from jaxchair.studies.sweep import run_sweep

    # The bench's scenarios, chunked as a user's sweep would be (not one chunk of all).
    spec = dataclasses.replace(
        bench_spec(samples, steps_for_batch(samples, T), "float64"), chunk_size=None
    )
    started = time.perf_counter()
    ds = run_sweep(spec, progress=False)
    return {
        "peak_rss_mib": peak_rss_mib(),
        "wall_s": time.perf_counter() - started,
        "chunk_size": int(ds.attrs["chunk_size"]),
        "cold_compile_s": float(ds.attrs["compile_seconds"]),
        "balanced": int(np.asarray(ds["balanced"].values).sum()),
    }


def sweep_peak_rss(samples: int = 1_000_000, T: float = 0.02) -> dict[str, Any]:
    """A `samples`-scenario QSMC Monte Carlo sweep (metrics only, in memory) in a fresh
    Python process; its peak RSS, wall seconds, chunk size and compile seconds (cold: the
    child has no persistent cache, so this is what a first call costs).

    The engine holds one chunk of scenarios at a time whatever the horizon, so memory is
    set by `samples` and the chunk size, not by `T` (the default keeps the run short).
    The child inherits this process's environment, XLA_FLAGS included.
    """
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(samples), str(T)],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        check=False,
    )
    if proc.returncode != 0:
        tail = " ".join(proc.stderr.strip().splitlines()[-1:]) or f"exit {proc.returncode}"
        raise RuntimeError(f"the {samples}-scenario sweep process failed: {tail}")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"samples": samples, "T": T, **result}
