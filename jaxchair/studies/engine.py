"""The batch engine: one compiled, vmapped, sharded metrics-only rollout per controller.

`Engine(spec, chunk_size, devices)` compiles on first use and runs chunks of scenarios;
`run_sweep`, `find_boundary`, the tuner's checks and the bench all drive it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxchair._validate import check_memory
from jaxchair.control import DEFAULT_MODEL, get_controller
from jaxchair.io import gains_to_dict
from jaxchair.physics import TABLE_2, get_model
from jaxchair.sim import (
    METRIC_FLAG_MEANINGS,
    METRIC_NAMES,
    Stages,
    build_run,
    closed_loop,
    simulate,
)
from jaxchair.studies._lanes import LaneQueue, lane_fns, run_lanes, segment_steps
from jaxchair.studies.spec import SCENARIO_DEFAULTS, SweepSpec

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
    """The dtype the engine computes `spec` in ("auto" computes in float32 first). float64
    without `jax_enable_x64` is refused: JAX would compute in float32, and the run's record
    would say float64."""
    if spec.precision == "float64" and not jax.config.jax_enable_x64:
        raise ValueError(
            'sweep spec: precision float64 needs jax.config.update("jax_enable_x64", '
            "True) before any computation (the command line sets it); or ask for "
            "precision float32"
        )
    return jnp.float64 if spec.precision == "float64" else jnp.float32


def spec_stages(spec: SweepSpec) -> Stages:
    """The realism stages every scenario of `spec` compiles in (`jaxchair.sim.stages_of`
    of its realism, config and axes)."""
    return spec.stages


def lane_run(spec: SweepSpec, controller_name: str) -> tuple[Any, Any, Callable[[dict], tuple]]:
    """`(model, controller, point -> (scenario, gains))` of one lane of `controller_name`'s
    batch.

    `point` maps each swept input name to one scenario's value (and, where the spec has
    noise, `scenario_index` to its flat index, which sets its noise key); everything else
    comes from the spec (fixed values, nominal parameters, gains, config, which realism
    options are compiled in). The gains come cast to the run's dtype, as `simulate` casts
    them.
    """
    controller = get_controller(controller_name)
    model = get_model(DEFAULT_MODEL[controller_name], motor_reaction=spec.realism.motor_reaction)
    nominal = TABLE_2.replace(**spec.params)
    base_gains = {**gains_to_dict(controller.default_gains), **spec.gains.get(controller_name, {})}
    dtype = _dtype(spec)
    fixed = {**SCENARIO_DEFAULTS, **spec.fixed}
    stages = spec_stages(spec)  # one program for every lane, whatever its point

    def scenario_of(point: dict[str, Any]) -> tuple[Any, Any]:
        inputs = {k: v for k, v in {**fixed, **point}.items() if k != INDEX}
        built = build_run(
            model,
            controller,
            inputs,
            spec.realism,
            spec.config,
            nominal=nominal,
            gains=base_gains,
            stages=stages,
            index=point[INDEX] if stages.noise else 0,
            dtype=dtype,
        )
        return built.scenario, built.gains

    return model, controller, scenario_of


def batch_metrics_fn(spec: SweepSpec, controller_name: str) -> Callable[[dict[str, Any]], Any]:
    """`points -> Metrics` for one controller: the vmapped full-horizon metrics-only rollout
    (not jitted), `simulate` itself on every lane (`lane_run` says what `points` holds)."""
    model, controller, scenario_of = lane_run(spec, controller_name)

    def one(point: dict[str, Any]):
        scenario, gains = scenario_of(point)
        return simulate(
            model, controller, scenario, gains, config=spec.config, record=False
        ).metrics

    return jax.vmap(one)


def bytes_per_scenario(spec: SweepSpec) -> int:
    """Working memory of one scenario of a chunk: `BYTES_PER_SCENARIO` plus the carried
    buffer of delayed measurements (of up to 3 coordinates: the pendulum model)."""
    itemsize = jnp.dtype(_dtype(spec)).itemsize
    return BYTES_PER_SCENARIO + spec.config.delay_buffer_bytes(3, itemsize)


def results_bytes(spec: SweepSpec) -> int:
    """Memory a sweep's results take, from its counts alone: the points, every controller's
    metrics, and the labelled dataset's copy of them, 8 bytes a value. Drawing the points
    peaks lower (a Latin hypercube axis at about 9 columns while it is drawn)."""
    columns = len(spec.axes) + 2 * len(spec.controllers) * len(METRIC_NAMES)
    return spec.n_points * columns * 8


def check_results_memory(spec: SweepSpec) -> None:
    """Refuse a sweep whose results would not fit in memory, from the counts, before a
    single point is drawn (a 44000 x 44000 grid's points alone are 31 GB)."""
    if spec.grid:
        design = "a " + " x ".join(str(a.count) for a in spec.grid) + " grid"
    else:
        design = "random samples" if spec.random else "explicit points"
    check_memory(
        f"the results of {spec.n_points} scenarios ({design}) for {len(spec.controllers)} "
        "controller(s)",
        results_bytes(spec),
    )


def check_sweep_memory(spec: SweepSpec, chunk_size: int) -> None:
    """Refuse, before computing, a sweep whose chunks or results would not fit in memory."""
    check_results_memory(spec)
    check_memory(
        f"a chunk of {chunk_size} scenarios (delay buffer of {spec.config.delay_periods} periods)",
        chunk_size * bytes_per_scenario(spec),
    )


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


def blocked(fn: Callable[[Any], Any], n: int, n_devices: int, block: int) -> Callable:
    """`fn` (vmapped over a pytree whose leaves have a leading axis of length `n`, sharded
    over `n_devices`) as a loop over blocks of `block` scenarios per device; `fn` itself if
    there is at most one block per device or the blocks do not divide the chunk."""
    per_device = n // n_devices
    if n % n_devices or per_device <= block or per_device % block:
        return fn
    k = per_device // block

    def run(tree: Any) -> Any:
        # (n, ...) -> (k, devices * block, ...): the looped axis is not the sharded one, and
        # each device's slice of a row is one of its blocks. Rows are flat, not (devices,
        # block) under a second vmap: the same compiled program, traced in 0.29-0.40 s
        # instead of 0.49-0.63 s at batch 16384 (most of what a compile from the cache pays).
        split = jax.tree_util.tree_map(
            lambda v: (
                v.reshape(n_devices, k, block, *v.shape[1:])
                .swapaxes(0, 1)
                .reshape(k, n_devices * block, *v.shape[1:])
            ),
            tree,
        )
        out = jax.lax.map(fn, split)
        return jax.tree_util.tree_map(
            lambda v: (
                v.reshape(k, n_devices, block, *v.shape[2:]).swapaxes(0, 1).reshape(n, *v.shape[2:])
            ),
            out,
        )

    return run


def _shaped(tree: Any, sharding: Any) -> Any:
    """`tree`'s shapes and dtypes, placed with `sharding` (what `jit(...).lower` takes)."""
    return jax.tree_util.tree_map(
        lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding), tree
    )


LANE_BLOCKS = 2
"""Cache-sized blocks per device that early exit keeps busy on a CPU (`Engine.lanes_of`):
few lanes, so the last scenarios of a sweep leave few lanes idle, but enough that a segment
call is long against its host round trip (docs/sweeps.md, "Early exit")."""


class Engine:
    """One compiled, sharded batch function per controller, built on first use.

    With `spec.stop_at` "fall" or "overrun" (early exit), `run` and `stream` retire decided
    scenarios and refill their lanes (`jaxchair.studies._lanes`); with "horizon", and
    always through `compile`, every scenario of a chunk runs to T in one call.
    """

    def __init__(
        self,
        spec: SweepSpec,
        chunk_size: int,
        devices: list[Any],
        *,
        lanes: int | None = None,
        segment: int | None = None,
    ) -> None:
        """Arguments: the sweep `spec`, scenarios per compiled chunk, the devices, and for
        early exit the lanes (default `lanes_of`; a multiple of the devices) and steps per
        segment (default `segment_steps(n_steps)`)."""
        self.spec = spec
        self.chunk_size = chunk_size
        self.devices = devices if chunk_size % len(devices) == 0 else devices[:1]
        self._lanes, self._segment = lanes, segment
        self._fns: dict[str, Any] = {}
        self._lane_fns: dict[str, Any] = {}
        self._shardings: dict[str, Any] = {}
        self.compile_seconds: dict[str, float] = {}
        self.lane_steps = 0
        """Steps integrated, idle lanes' and a chunk's padding included: against `n_steps`
        per scenario, what early exit saved."""

    @property
    def early_exit(self) -> bool:
        return self.spec.stop_at != "horizon"

    @property
    def segment(self) -> int:
        """Steps per segment of early exit."""
        return self._segment or segment_steps(self.spec.config.n_steps)

    def lanes_of(self, controller: str) -> int:
        """Lanes early exit keeps busy: on CPUs `LANE_BLOCKS` cache-sized blocks per device
        (at most a chunk); on other devices a chunk, which they need to be full."""
        devices = self.devices_of(controller)
        if self._lanes is not None:
            if self._lanes < 1 or self._lanes % len(devices):
                raise ValueError(
                    f"engine: lanes must be a positive multiple of the {len(devices)} "
                    f"devices {controller!r} runs on, got {self._lanes}"
                )
            return self._lanes
        if devices[0].platform != "cpu":
            return self.chunk_size
        n = len(devices) * LANE_BLOCKS * scan_block(_dtype(self.spec))
        return min(n, -(-self.chunk_size // len(devices)) * len(devices))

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
                    self._block(controller, self.chunk_size),
                ),
                out_shardings=sharding,
            )
            start = time.perf_counter()
            self._fns[controller] = fn.lower(
                _shaped(self._example(self.chunk_size), sharding)
            ).compile()
            self.compile_seconds[controller] = time.perf_counter() - start
        return self._fns[controller]

    def prepare(self, controller: str) -> None:
        """Compile what `run` and `stream` will call for `controller` (so a caller can time
        the compile apart from the compute)."""
        if self.early_exit:
            self.compile_lanes(controller)
        else:
            self.compile(controller)

    def _block(self, controller: str, n: int) -> int:
        # Cache-sized blocks are for CPUs; a GPU wants the whole chunk at once.
        cpu = self.devices_of(controller)[0].platform == "cpu"
        return scan_block(_dtype(self.spec)) if cpu else n

    def compile_lanes(self, controller: str) -> tuple[Any, Any, Any]:
        """The compiled `(start, advance, refill)` of early exit over `lanes_of(controller)`
        lanes (compiled on first call; timed in `compile_seconds`); `start` is `refill`
        of every lane."""
        if controller not in self._lane_fns:
            n, sharding = self.lanes_of(controller), self.sharding_of(controller)
            n_devices = len(self.devices_of(controller))
            model, ctrl, scenario_of = lane_run(self.spec, controller)
            simulator = closed_loop(model, ctrl, self.spec.config)
            fns = lane_fns(
                simulator, ctrl, scenario_of, self.spec.config, self.spec.stop_at, self.segment
            )
            advance = blocked(
                lambda args: jax.vmap(fns.advance)(*args), n, n_devices, self._block(controller, n)
            )

            points = _shaped(self._example(n), sharding)
            carry = _shaped(jax.eval_shape(jax.vmap(fns.start), points), sharding)
            take = jax.ShapeDtypeStruct((n,), jnp.bool_, sharding=sharding)
            start = time.perf_counter()
            advance_fn = (
                jax.jit(lambda c, p: advance((c, p)), out_shardings=sharding)
                .lower(carry, points)
                .compile()
            )
            refill_fn = (
                jax.jit(jax.vmap(fns.refill), out_shardings=sharding)
                .lower(carry, points, points, take)
                .compile()
            )

            def first(device_points: dict[str, Any]) -> Any:
                # Every lane refilled from nothing: one compiled program starts every
                # scenario, the first lanes' as the later ones'.
                blank = jax.tree_util.tree_map(
                    lambda s: jax.device_put(np.zeros(s.shape, s.dtype), sharding), carry
                )
                every = jax.device_put(np.ones(n, bool), sharding)
                return refill_fn(blank, device_points, device_points, every)[0]

            self._lane_fns[controller] = (first, advance_fn, refill_fn)
            self.compile_seconds[controller] = time.perf_counter() - start
        return self._lane_fns[controller]

    def _example(self, n: int) -> dict[str, Any]:
        """The shapes of a batch of `n` scenarios' inputs (`put` casts to these dtypes)."""
        example = {k: jax.ShapeDtypeStruct((n,), _dtype(self.spec)) for k in self.spec.axes}
        if spec_stages(self.spec).noise:
            example[INDEX] = jax.ShapeDtypeStruct((n,), jnp.int32)
        return example

    def _put(self, name: str | None, v: np.ndarray, sharding: Any) -> Any:
        """Input column `name` (None: a refill mask) on the devices, in the dtype the
        compiled calls take (`_example`): the index int32, a mask bool, inputs the spec's."""
        kind = np.bool_ if name is None else np.int32 if name == INDEX else _dtype(self.spec)
        return jax.device_put(np.asarray(v, dtype=kind), sharding)

    def stream(
        self, controller: str, jobs: Iterable[tuple[Any, dict[str, np.ndarray], int]]
    ) -> Iterator[tuple[Any, dict[str, np.ndarray], float]]:
        """Every job's metrics, as `(key, metrics, seconds)` in the order jobs finish.

        `jobs` are `(key, points, start)`: columns of at least one scenario's inputs and
        the flat index of the first (noise keys). With early exit their scenarios share
        the lanes, so one job's last scenarios run beside the next job's first; `seconds`
        is the compute time since the previous job finished. Without, job by job.
        """
        if not self.early_exit:
            for key, points, start in jobs:
                t0 = time.perf_counter()
                metrics = self.run(controller, points, start)
                yield key, metrics, time.perf_counter() - t0
            return
        fns = self.compile_lanes(controller)
        sharding = self.sharding_of(controller)
        queue = LaneQueue(jobs, INDEX if spec_stages(self.spec).noise else None)
        t0 = time.perf_counter()
        lanes = self.lanes_of(controller)

        def put(name: str | None, v: np.ndarray) -> Any:
            return self._put(name, v, sharding)

        for key, metrics, segments in run_lanes(fns, lanes, queue, put):
            self.lane_steps += segments * lanes * self.segment
            yield key, metrics, time.perf_counter() - t0
            t0 = time.perf_counter()  # the caller's work on the job (saving it) not counted

    def run(
        self, controller: str, points: dict[str, np.ndarray], start: int = 0
    ) -> dict[str, np.ndarray]:
        """Metrics of `n` scenarios; `start` is the flat index of the first (noise keys),
        unless `points` holds each one's own (`INDEX`, where the spec has noise).

        With early exit, through the lanes; without, in calls of the compiled chunk (the
        last one padded, then trimmed).
        """
        n = len(next(iter(points.values())))
        dtype = _dtype(self.spec)
        if self.early_exit:
            if n == 0:
                return {
                    m: np.zeros(0, bool if m in METRIC_FLAG_MEANINGS else dtype)
                    for m in METRIC_NAMES
                }
            ((_, metrics, _),) = self.stream(controller, [(None, points, start)])
            return metrics
        if n > self.chunk_size:
            parts = [
                self.run(
                    controller,
                    {k: v[lo : lo + self.chunk_size] for k, v in points.items()},
                    start + lo,
                )
                for lo in range(0, n, self.chunk_size)
            ]
            return {name: np.concatenate([p[name] for p in parts]) for name in METRIC_NAMES}
        pad = self.chunk_size - n
        sharding = self.sharding_of(controller)
        points = dict(points)
        if spec_stages(self.spec).noise and INDEX not in points:
            points[INDEX] = np.arange(start, start + n)
        batch = {
            k: self._put(k, np.pad(np.asarray(v), (0, pad), mode="edge"), sharding)
            for k, v in points.items()
        }
        metrics = self.compile(controller)(batch)
        self.lane_steps += self.chunk_size * self.spec.config.n_steps
        return {name: np.asarray(getattr(metrics, name))[:n] for name in METRIC_NAMES}
