"""Early exit with lane refill ("continuous batching") for the batch engine.

A fixed number of lanes, each a scenario with its own clock (`SimCarry.step`), advances in
segments of K steps. After each segment the host retires the lanes whose verdict is decided
(`SweepSpec.stop_at`) or whose horizon is done, and starts pending scenarios in them, so the
compiled shapes never change and no lane integrates a frozen state for long. The queue lives
on the host, between compiled segment calls (why: docs/sweeps.md, "Early exit").

`lane_fns` gives the three per-lane pure functions; `LaneQueue` feeds scenarios of several
jobs (a sweep's chunks) into the lanes and hands back each job's metrics once all its
scenarios are retired.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxchair._xla.barriers import shared_predicate
from jaxchair.sim import METRIC_NAMES, input_validity, metrics_finalize

SEGMENT_STEPS = 1000
"""Steps per segment at most: a lane that is decided mid-segment idles to its end, on
average half a segment (2.5 % of a 20 s horizon at 1 ms), while each segment costs one
host round trip (docs/sweeps.md, "Early exit")."""


class LaneFns(NamedTuple):
    """One lane's pure functions (vmap them over lanes):

    - `start(point) -> carry`: the scenario's initial carry (`Simulator.init`).
    - `advance(carry, point) -> (carry, done, metrics)`: `steps` more steps (none past the
      horizon), whether the lane is done, and its metrics as they stand (`Metrics`).
    - `refill(carry, point, fresh, take) -> (carry, point)`: a fresh scenario's start
      where `take`, the lane as it was elsewhere.
    """

    start: Callable[..., Any]
    advance: Callable[..., Any]
    refill: Callable[..., Any]


def _select(take: Any, new: Any, old: Any) -> Any:
    return jax.tree_util.tree_map(lambda a, b: jnp.where(take, a, b), new, old)


def segment_steps(n_steps: int, target: int = SEGMENT_STEPS) -> int:
    """Steps per segment: the largest divisor of `n_steps` in [target/2, target] (every lane
    then ends its horizon on a segment's last step), else `target` (a lane past its
    horizon does not move), or `n_steps` if that is shorter."""
    if n_steps <= target:
        return n_steps
    for k in range(target, target // 2 - 1, -1):
        if n_steps % k == 0:
            return k
    return target


def lane_fns(
    simulator: Any,
    controller: Any,
    scenario_of: Callable,
    config: Any,
    stop_at: str,
    steps: int,
) -> LaneFns:
    """The lane functions of `simulator` (`closed_loop` of `controller`) on scenarios
    `scenario_of(point) -> (scenario, gains)` (`jaxchair.studies.engine.lane_run`), `steps`
    per segment, retiring at `stop_at` ("fall" or "overrun", `SweepSpec.stop_at`). A lane
    whose inputs are not a chair reports `invalid_input`, as `simulate` does."""
    n_steps = config.n_steps

    def start(point: dict[str, Any]) -> Any:
        scenario, gains = scenario_of(point)
        return simulator.init(scenario, gains)

    def advance(carry: Any, point: dict[str, Any]) -> tuple[Any, Any, Any]:
        scenario, gains = scenario_of(point)

        def body(c: Any, i: Any) -> tuple[Any, None]:
            # Each lane has its own clock, so `c.step` is batched: the scan's own counter
            # keeps the step's fusion barriers (and its bits) those of `simulate`.
            with shared_predicate(i >= 0):
                new, _ = simulator.step(c, scenario, gains)
            if n_steps % steps:  # a lane may reach T inside a segment: it stays there
                new = _select(c.step < n_steps, new, c)
            if stop_at == "overrun":  # held where it overran, as a fall is: its numbers so far
                new = _select(c.metrics.max_abs_theta_p <= config.theta_p_max, new, c)
            return new, None

        carry, _ = jax.lax.scan(body, carry, jnp.arange(steps))
        invalid = ~input_validity(controller, scenario, gains, config)
        metrics = metrics_finalize(
            carry.metrics, carry.state, scenario.reference.omega_d, config, invalid=invalid
        )
        done = ~carry.metrics.alive | (carry.step >= n_steps)
        if stop_at == "overrun":
            done = done | metrics.pendulum_overrun
        return carry, done, metrics

    def refill(carry: Any, point: dict[str, Any], fresh: dict[str, Any], take: Any) -> Any:
        return _select(take, start(fresh), carry), _select(take, fresh, point)

    return LaneFns(start, advance, refill)


class _Job:
    """One job's scenarios (a sweep's chunk) and the metrics of those retired so far."""

    def __init__(self, number: int, key: Any, points: dict[str, np.ndarray], start: int):
        self.number, self.key, self.points, self.start = number, key, points, start
        self.n = len(next(iter(points.values())))
        if self.n == 0:
            raise ValueError(f"job {key!r} has no scenarios")
        self.next = 0  # the first scenario not yet given a lane
        self.left = self.n  # scenarios not yet retired
        self.metrics: dict[str, np.ndarray] = {}


class LaneQueue:
    """Scenarios of `jobs`, taken in order, for lanes that free up.

    Arguments:
    - `jobs`: `(key, points, start)` triples: a job's columns of scenario inputs (at least
      one scenario) and the flat index of its first scenario (its noise keys). Read one
      at a time, as lanes need them, so a long sweep's jobs need not all be in memory.
    - `index`: the input name that carries each scenario's flat index, or None; a job's
      points may hold it (scenarios picked from a sweep), else it counts from `start`.
    """

    def __init__(self, jobs: Iterable[tuple[Any, dict[str, np.ndarray], int]], index: str | None):
        self._jobs = iter(jobs)
        self._index = index
        self._open: list[_Job] = []  # jobs with scenarios not yet given a lane
        self.jobs: dict[int, _Job] = {}  # jobs with scenarios not yet retired, by number
        self._count = 0

    def take(self, m: int) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Up to `m` pending scenarios: each one's job number and index in that job, and
        their inputs (columns)."""
        owners: list[np.ndarray] = []
        local: list[np.ndarray] = []
        columns: dict[str, list[np.ndarray]] = {}
        while m > 0:
            if not self._open:
                nxt = next(self._jobs, None)
                if nxt is None:
                    break
                job = _Job(self._count, *nxt)
                self._count += 1
                self._open.append(job)
                self.jobs[job.number] = job
            job = self._open[0]
            lo, hi = job.next, min(job.n, job.next + m)
            job.next = hi
            owners.append(np.full(hi - lo, job.number))
            local.append(np.arange(lo, hi))
            for name, v in job.points.items():
                columns.setdefault(name, []).append(np.asarray(v)[lo:hi])
            if self._index is not None and self._index not in job.points:
                columns.setdefault(self._index, []).append(np.arange(lo, hi) + job.start)
            m -= hi - lo
            if hi == job.n:
                self._open.pop(0)
        if not owners:
            return np.zeros(0, int), np.zeros(0, int), {}
        # Host columns in one dtype each (inputs float64, the index int64) whatever a job
        # gave, so a later job's values are never cast to an earlier one's kind.
        flat = {
            k: np.concatenate(v).astype(np.int64 if k == self._index else np.float64)
            for k, v in columns.items()
        }
        return np.concatenate(owners), np.concatenate(local), flat

    def record(self, owner: np.ndarray, where: np.ndarray, values: dict) -> list[_Job]:
        """Store the metrics `values` of retired scenarios (their jobs `owner`, indices
        `where` in them); the jobs this completes, which leave the queue."""
        complete = []
        for number in np.unique(owner):
            job = self.jobs[int(number)]
            mine = owner == number
            if not job.metrics:
                job.metrics = {k: np.empty(job.n, dtype=v.dtype) for k, v in values.items()}
            for k, v in values.items():
                job.metrics[k][where[mine]] = v[mine]
            job.left -= int(mine.sum())
            if job.left == 0:
                complete.append(self.jobs.pop(job.number))
        return complete


IDLE = -1
"""The owner of a lane with no scenario (its computation is discarded)."""


def run_lanes(
    fns: tuple[Callable, Callable, Callable],
    lanes: int,
    queue: LaneQueue,
    put: Callable[[str | None, np.ndarray], Any],
) -> Iterator[tuple[Any, dict[str, np.ndarray], int]]:
    """Run every scenario of `queue` on `lanes` lanes with the compiled `(start, advance,
    refill)`; yield `(key, metrics, segments)` for each job once all its scenarios are
    retired (in the order they finish), `segments` the segments run since the last yield.
    `put(name, column)` places the host column of input `name` (None: the refill mask) on
    the devices, in the dtype the compiled calls take."""
    start, advance, refill = fns
    owner, where, points = queue.take(lanes)
    if not len(owner):
        return
    pad = lanes - len(owner)
    # Spare lanes repeat the last scenario, as a padded chunk does; their results are dropped.
    host = {k: np.pad(v, (0, pad), mode="edge") for k, v in points.items()}
    owner = np.pad(owner, (0, pad), constant_values=IDLE)
    where = np.pad(where, (0, pad))
    device_points = {k: put(k, v) for k, v in host.items()}
    carry = start(device_points)
    segments = 0
    while (owner != IDLE).any():
        carry, done, metrics = advance(carry, device_points)
        segments += 1
        retired = np.flatnonzero(np.asarray(done) & (owner != IDLE))
        if not len(retired):
            continue
        values = {name: np.asarray(getattr(metrics, name))[retired] for name in METRIC_NAMES}
        for job in queue.record(owner[retired], where[retired], values):
            yield job.key, job.metrics, segments
            segments = 0
        owner[retired] = IDLE
        new_owner, new_where, fresh = queue.take(len(retired))
        if not len(new_owner):
            continue
        filled = retired[: len(new_owner)]
        owner[filled], where[filled] = new_owner, new_where
        take = np.zeros(lanes, bool)
        take[filled] = True
        for k, v in fresh.items():  # a new array: the devices may share the old one's memory
            host[k] = host[k].copy()
            host[k][filled] = v
        carry, device_points = refill(
            carry, device_points, {k: put(k, v) for k, v in host.items()}, put(None, take)
        )
