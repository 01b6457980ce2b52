"""The batch engine: one compiled, vmapped, sharded metrics-only rollout per controller.

`Engine(spec, chunk_size, devices)` compiles on first use and runs chunks of scenarios;
`run_sweep`, `find_boundary`, the tuner's checks and the bench all drive it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxchair._validate import check_memory
from jaxchair.control import DEFAULT_MODEL, get_controller
from jaxchair.io._files import gains_to_dict
from jaxchair.physics._params import PARAM_NAMES, TABLE_2
from jaxchair.physics._registry import get_model
from jaxchair.sim._loop import make_scenario, simulate
from jaxchair.sim._metrics import (
    METRIC_NAMES,
)
from jaxchair.sim._realism import realism_objects, sensing_key
from jaxchair.studies.spec import SweepSpec

# Memory budgeted per scenario of a chunk. XLA's temporaries are only ~150 B per scenario;
# the margin covers the inputs, the 20 result arrays, their host copies and the chunk file
# (measured peaks: docs/benchmarks.md).
BYTES_PER_SCENARIO = 16 * 1024
# Larger chunks run faster on CPU (QSMC on the 121 x 71 grid, one device: 7.6e5 steps/s at
# 2148 per chunk, 1.0e6 at 8591); past this, progress and crash losses get too coarse.
MAX_CHUNK = 16384
INDEX = "scenario_index"
"""The batch input holding each scenario's flat index (its noise key), where noise is on."""


def _dtype(spec: SweepSpec) -> Any:
    return jnp.float64 if spec.precision == "float64" else jnp.float32


def batch_metrics_fn(spec: SweepSpec, controller_name: str) -> Callable[[dict[str, Any]], Any]:
    """`points -> Metrics` for one controller: the vmapped metrics-only rollout (not jitted).

    `points` maps each swept input name to an array of scenarios (and, where the spec has
    noise, `scenario_index` to each scenario's flat index, which sets its noise key);
    everything else comes from the spec (fixed values, nominal parameters, gains, config,
    which realism options are compiled in).
    """
    controller = get_controller(controller_name)
    model = get_model(DEFAULT_MODEL[controller_name], motor_reaction=spec.realism.motor_reaction)
    nominal = TABLE_2.replace(**spec.params)
    base_gains = {**gains_to_dict(controller.default_gains), **spec.gains.get(controller_name, {})}
    config = spec.config
    dtype = _dtype(spec)
    fixed = spec.scenario_values
    plant_deltas = spec.realism.plant_deltas or None
    has_actuators, has_noise, has_push = spec.has_actuators, spec.has_noise, spec.has_push

    def one(point: dict[str, Any]):
        values = {**fixed, **point}
        key = sensing_key(spec.realism.noise_seed, point[INDEX]) if has_noise else None
        actuators, sensing, push = realism_objects(
            values, has_actuators, has_noise, key, push=has_push
        )
        scenario = make_scenario(
            model,
            theta_b0=values["theta_b0"],
            omega_d=values["omega_d"],
            delta_m_b=values["delta_m_b"],
            nominal=nominal,
            plant_deltas=plant_deltas,
            dtype=dtype,
            actuators=actuators,
            sensing=sensing,
            push=push,
        )
        plant = {k: values[k] for k in PARAM_NAMES if k in values}
        if "m_b" in plant:  # an absolute plant mass, plus any Δm_b
            plant["m_b"] = plant["m_b"] + values["delta_m_b"]
        if plant:
            plant = {k: jnp.asarray(v, dtype) for k, v in plant.items()}
            scenario = dataclasses.replace(
                scenario, plant=dataclasses.replace(scenario.plant, **plant)
            )
        gains = controller.gains_type(
            **{**base_gains, **{k: values[k] for k in controller.gain_names if k in values}}
        )
        return simulate(model, controller, scenario, gains, config=config, record=False).metrics

    return jax.vmap(one)


def bytes_per_scenario(spec: SweepSpec) -> int:
    """Working memory of one scenario of a chunk: `BYTES_PER_SCENARIO` plus the carried
    buffer of delayed measurements (of up to 3 coordinates: the pendulum model)."""
    itemsize = jnp.dtype(_dtype(spec)).itemsize
    return BYTES_PER_SCENARIO + spec.config.delay_buffer_bytes(3, itemsize)


def check_sweep_memory(spec: SweepSpec, chunk_size: int) -> None:
    """Refuse, before computing, a sweep whose chunks or results would not fit in memory."""
    check_memory(
        f"a chunk of {chunk_size} scenarios (delay buffer of {spec.config.delay_periods} periods)",
        chunk_size * bytes_per_scenario(spec),
    )
    # The points, every controller's metrics, and the labelled dataset's copy of them.
    columns = len(spec.axes) + 2 * len(spec.controllers) * len(METRIC_NAMES)
    check_memory(f"the results of {spec.n_points} scenarios", spec.n_points * columns * 8)


def default_chunk_size(spec: SweepSpec, n_devices: int) -> int:
    """Scenarios per compiled call, a multiple of the device count.

    `spec.chunk_size` if given (at most the scenario count); otherwise as large as
    `MAX_CHUNK` and the memory budget allow, with the points split evenly so the last chunk
    is not mostly padding (8591 points make one chunk of 8592 on two devices, not 8192 plus
    a padded 8192).
    """
    if spec.chunk_size is not None:
        # Never more than the sweep: a 5-scenario sweep asked for chunks of 10^8 would
        # allocate (and pad) 10^8 scenarios.
        size = min(spec.chunk_size, spec.n_points)
    else:
        budget = int(spec.memory_budget_mb * 2**20 // bytes_per_scenario(spec))
        target = max(1, min(MAX_CHUNK, budget))
        n_chunks = -(-spec.n_points // target)
        size = -(-spec.n_points // n_chunks)
    size = max(size, 1)
    return -(-size // n_devices) * n_devices


SCAN_BLOCK_BYTES = 4096
"""Bytes of one per-scenario column in a block (CPU devices): a chunk with more scenarios
per device than `scan_block` gives is cut into blocks that one compiled call loops over
(`lax.map`), with bitwise-equal metrics, so that the step's ~150 columns stay in a core's
L2 cache. 4 KiB was the fastest size measured (docs/benchmarks.md)."""


def scan_block(dtype: Any) -> int:
    """Scenarios per block for columns of `dtype` (`SCAN_BLOCK_BYTES` each)."""
    return max(1, SCAN_BLOCK_BYTES // jnp.dtype(dtype).itemsize)


def blocked(fn: Callable[[dict[str, Any]], Any], n: int, n_devices: int, block: int) -> Callable:
    """`fn` (vmapped over 1-D input columns of length `n`, sharded over `n_devices`) as a
    loop over blocks of `block` scenarios per device; `fn` itself if there is at most one
    block per device or the blocks do not divide the chunk."""
    per_device = n // n_devices
    if n % n_devices or per_device <= block or per_device % block:
        return fn
    k = per_device // block

    def run(points: dict[str, Any]) -> Any:
        # (n,) -> (k, devices * block): the looped axis is not the sharded one, and each
        # device's slice of a row is one of its blocks. Rows are flat, not (devices, block)
        # under a second vmap: the same compiled program, traced in 0.29-0.40 s instead of
        # 0.49-0.63 s at batch 16384 (most of what a compile from the cache pays).
        split = {
            a: v.reshape(n_devices, k, block).swapaxes(0, 1).reshape(k, n_devices * block)
            for a, v in points.items()
        }
        out = jax.lax.map(fn, split)
        return jax.tree_util.tree_map(
            lambda v: v.reshape(k, n_devices, block).swapaxes(0, 1).reshape(n), out
        )

    return run


class Engine:
    """One compiled, sharded batch function per controller, built on first use."""

    def __init__(self, spec: SweepSpec, chunk_size: int, devices: list[Any]) -> None:
        self.spec = spec
        self.chunk_size = chunk_size
        self.devices = devices if chunk_size % len(devices) == 0 else devices[:1]
        self._fns: dict[str, Any] = {}
        self._shardings: dict[str, Any] = {}
        self.compile_seconds: dict[str, float] = {}

    def devices_of(self, controller: str) -> list[Any]:
        """The devices `controller`'s chunks are sharded over: all of `devices`, except on
        several CPU host devices for a controller whose `prepare` step (LQR's Riccati
        solve) is batched, because the sweep varies what it depends on (a gain or ω_d).
        Batched, its solves are LAPACK calls that have deadlocked XLA:CPU with two host
        devices on two cores (a 375-scenario LQR sweep with gain axes never returned); one
        device runs them. With fixed gains and ω_d the solve is one, and nothing changes."""
        several_cpus = len(self.devices) > 1 and self.devices[0].platform == "cpu"
        ctrl = get_controller(controller)
        batched = any(a in self.spec.axes for a in (*ctrl.gain_names, "omega_d"))
        if several_cpus and ctrl.prepare is not None and batched:
            return self.devices[:1]
        return self.devices

    def sharding_of(self, controller: str) -> Any:
        """The scenario-axis sharding over `devices_of(controller)`, made once."""
        if controller not in self._shardings:
            mesh = jax.sharding.Mesh(np.array(self.devices_of(controller)), ("scenario",))
            self._shardings[controller] = jax.sharding.NamedSharding(
                mesh, jax.sharding.PartitionSpec("scenario")
            )
        return self._shardings[controller]

    def compile(self, controller: str):
        """The compiled batch of `controller` (compiled on first call; timed separately)."""
        if controller not in self._fns:
            devices, sharding = self.devices_of(controller), self.sharding_of(controller)
            fn = jax.jit(
                blocked(
                    batch_metrics_fn(self.spec, controller),
                    self.chunk_size,
                    len(devices),
                    # Cache-sized blocks are for CPUs; a GPU wants the whole chunk at once.
                    scan_block(_dtype(self.spec))
                    if devices[0].platform == "cpu"
                    else self.chunk_size,
                ),
                out_shardings=sharding,
            )
            example = {
                k: jax.ShapeDtypeStruct((self.chunk_size,), _dtype(self.spec), sharding=sharding)
                for k in self.spec.axes
            }
            if self.spec.has_noise:
                example[INDEX] = jax.ShapeDtypeStruct(
                    (self.chunk_size,), jnp.int32, sharding=sharding
                )
            start = time.perf_counter()
            self._fns[controller] = fn.lower(example).compile()
            self.compile_seconds[controller] = time.perf_counter() - start
        return self._fns[controller]

    def run(
        self, controller: str, points: dict[str, np.ndarray], start: int = 0
    ) -> dict[str, np.ndarray]:
        """Metrics of a chunk of `n <= chunk_size` scenarios (padded, then trimmed); `start`
        is the flat index of its first scenario (noise keys)."""
        n = len(next(iter(points.values())))
        pad = self.chunk_size - n
        dtype = _dtype(self.spec)
        sharding = self.sharding_of(controller)
        points = dict(points)
        if self.spec.has_noise:
            points[INDEX] = np.arange(start, start + n)

        def put(k: str, v: np.ndarray) -> Any:
            v = np.asarray(v, dtype=np.int32 if k == INDEX else dtype)
            return jax.device_put(np.pad(v, (0, pad), mode="edge"), sharding)

        batch = {k: put(k, v) for k, v in points.items()}
        metrics = self.compile(controller)(batch)
        return {name: np.asarray(getattr(metrics, name))[:n] for name in METRIC_NAMES}
