"""Closed-loop simulation: fixed-step RK4 with a zero-order-hold digital controller.

The simulator is an `(init, step)` pair (as in jax-md): `init(scenario)` builds the scan
carry, `step(carry, scenario, gains)` advances one RK4 step of `dt`. `simulate` runs it in
`lax.scan`, either recording the trajectory or carrying only the metrics. Nothing here is
jitted or vmapped: callers apply `jax.jit` / `jax.vmap` at the edge (sweeps, CLI).

Beyond the paper (all off by default, see `_realism`): a scenario's `actuators` (torque
limits, motor lag), `sensing` (measurement noise) and `push`, and the config's control
period and measurement delay; the sensor and actuator paths are chains of stages
(`_paths`), a scenario's own or a user's. The scenario itself is `_scenario`'s.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from jaxchair._pytree import is_concrete, pytree_dataclass
from jaxchair.control import Controller
from jaxchair.physics import ChairState, Model
from jaxchair.sim._checks import check_push_timing
from jaxchair.sim._config import SimConfig
from jaxchair.sim._metrics import (
    Metrics,
    MetricsAccumulator,
    metrics_finalize,
    metrics_init,
    metrics_update,
)
from jaxchair.sim._objects import push_at
from jaxchair.sim._paths import Drive, Stage, Tick, actuator_path, sensor_path
from jaxchair.sim._rk4 import plant_step
from jaxchair.sim._scenario import (
    Scenario,
    cast_floats,
    check_argument_kinds,
    check_pairing,
    check_run_inputs,
)
from jaxchair.sim._validity import input_validity


@pytree_dataclass
class SimCarry:
    """The scan carry: plant state, step index, held torques, and the metrics so far.

    `control_gains` holds what the controller's `prepare` made of the gains at `init`
    (`None` for controllers without one, which read the gains passed to `step`).
    `torques` are the commanded torques held since the last control instant. Where the
    run has a sensor or actuator path (chains of `jaxchair.sim.Stage`), `seen` is the reading
    the held command was computed from and `sensor_state`, `actuator_state` are the
    paths' states; each is `None` where its path is empty. `controller_state` is the
    state of a controller with memory (`Controller.init_state`), as its last control
    instant left it; `None` for a stateless controller.
    """

    state: ChairState
    step: Any
    torques: Any
    diagnostics: Any
    metrics: MetricsAccumulator
    control_gains: Any = None
    seen: Any = None
    sensor_state: Any = None
    actuator_state: Any = None
    controller_state: Any = None


class Simulator(NamedTuple):
    """A closed loop as an `(init, step)` pair of pure functions.

    - `init(scenario, gains) -> SimCarry`
    - `step(carry, scenario, gains) -> (carry, record)`, `record` a dict of this step's
      sample (t, q, dq, tau, power, diagnostics, alive; with actuators also `tau_cmd`, the
      commanded torque; with noise or delay also `q_meas`, `dq_meas`, what the controller
      read for the torque it holds; with a push, `push`, its force at the step's start).
    """

    init: Callable[[Scenario, Any], SimCarry]
    step: Callable[[SimCarry, Scenario, Any], tuple[SimCarry, dict]]


PathChoice = Stage | Callable[["Scenario"], Stage | None] | None
"""A `closed_loop` path: `None` (the scenario's own), a `Stage`, or `scenario -> Stage`."""


def closed_loop(
    model: Model,
    controller: Controller,
    config: SimConfig = SimConfig(),
    *,
    sensor: PathChoice = None,
    actuator: PathChoice = None,
) -> Simulator:
    """Build the `(init, step)` pair of `controller` driving `model` (SPEC, "Simulation").

    The controller runs at the start of every `config.control_every`-th step on what the
    sensor path gives it (the plant's state; with the scenario's `sensing`, noise; with
    the config's `delay_periods`, the reading of that many control instants earlier). Its
    torques are held until it runs again (zero-order hold) and pass the actuator path (the
    scenario's `actuators`: saturation, then lag) before they reach the plant.

    Arguments:
    - `model`, `controller`: the plant and the controller (written for that model).
    - `config`: horizon, step, control period, delay, thresholds (static).
    - `sensor`: the sensor path, a `Stage` from the plant's `ChairState` to the
      `ChairState` the controller reads (e.g. `chain(noise(sensing), my_stage,
      delay(2))`), run at control instants; or a function `scenario -> Stage` (under
      `vmap`, where a stage takes a scenario's own values). Default `None`: the scenario's
      (`sensor_path(scenario.sensing, config.delay_periods)`). A `Stage` replaces that
      path, so the scenario must then have no `sensing` and the config no delay (put
      `noise` and `delay` in the chain).
    - `actuator`: the actuator path, a `Stage` (or `scenario -> Stage`) from the held
      command to what drives the plant: a torque array (held over the step) or a `Drive`
      (e.g. `chain(my_stage, saturation(a), lag(a, dt))`), run every step. Default
      `None`: the scenario's (`actuator_path(scenario.actuators, config.dt)`). A `Stage`
      replaces it: the scenario must then have no `actuators`. A run counts its
      `saturated_fraction` where the scenario has `actuators` and the path ends in a
      `Drive`.
    """
    check_pairing(model, controller)
    every = config.control_every
    given_sensor, given_actuator = sensor, actuator  # `sensor`, `actuator` below: the paths run

    def paths(scenario: Scenario):  # static: which stages this scenario compiles in
        return (
            _path(
                given_sensor,
                scenario,
                "sensor",
                sensor_path(scenario.sensing, config.delay_periods),
                scenario.sensing is not None or config.delay_periods > 0,
                "sensing or delay",
            ),
            _path(
                given_actuator,
                scenario,
                "actuator",
                actuator_path(scenario.actuators, config.dt),
                scenario.actuators is not None,
                "actuators",
            ),
        )

    def run_controller(
        state: ChairState, t: Array, scenario: Scenario, gains: Any, memory: Any = None
    ):
        """(torques, diagnostics, controller state): a stateless law's state stays `None`."""
        if controller.init_state is None:
            return (
                *controller.control(state, t, scenario.reference, scenario.nominal, gains),
                None,
            )
        return controller.control(state, t, scenario.reference, scenario.nominal, gains, memory)

    def init(scenario: Scenario, gains: Any) -> SimCarry:
        sensor, actuator = paths(scenario)
        state = scenario.initial
        t0 = jnp.zeros_like(state.q[0])
        step0 = jnp.array(0, dtype=jnp.int32)
        tick = Tick(step=step0, instant=step0)
        control_gains = None
        if controller.prepare is not None:
            control_gains = controller.prepare(scenario.nominal, scenario.reference, gains)
            gains = control_gains
        seen, sensor_state = (state, None) if sensor is None else sensor.init(state, tick)
        memory = None
        if controller.init_state is not None:
            memory = controller.init_state(seen, scenario.nominal, scenario.reference, gains)
        # This call only gives the torques' and diagnostics' shapes (step 0 is a control
        # instant and replaces them), so its controller state is dropped: step 0's call
        # is the first to advance it.
        torques, diagnostics, _ = run_controller(seen, t0, scenario, gains, memory)
        actuator_state = None
        if actuator is not None:
            actuator_state = actuator.init(torques, tick)[1]
        return SimCarry(
            state=state,
            step=step0,
            torques=torques,
            diagnostics=diagnostics,
            metrics=metrics_init(state, config),
            control_gains=control_gains,
            seen=None if sensor is None else seen,
            sensor_state=sensor_state,
            actuator_state=actuator_state,
            controller_state=memory,
        )

    def sense_and_control(
        sensor: Stage | None, carry: SimCarry, scenario: Scenario, gains: Any, t: Array, tick: Tick
    ):
        """At a control instant, the sensor path's reading and the controller's new
        torques and state; in between, the held ones (zero-order hold)."""
        memory = carry.controller_state

        def control_now():
            if sensor is None:
                return (*run_controller(carry.state, t, scenario, gains, memory), None, None)
            seen, sensor_state = sensor.apply(carry.state, carry.sensor_state, tick)
            return (*run_controller(seen, t, scenario, gains, memory), seen, sensor_state)

        if every == 1:
            return control_now()
        held = (carry.torques, carry.diagnostics, memory, carry.seen, carry.sensor_state)
        return jax.lax.cond(carry.step % every == 0, control_now, lambda: held)

    def actuate(
        actuator: Stage | None, carry: SimCarry, torques: Array, tick: Tick, scenario: Scenario
    ):
        """The actuator path: what drives the plant over the step, the torque sampled at
        its start, at a control instant whether a limit was exceeded and by how much, the
        path's state."""
        if actuator is None:
            return torques, torques, None, None
        out, actuator_state = actuator.apply(torques, carry.actuator_state, tick)
        if not isinstance(out, Drive):  # a user's path: one torque, held over the step
            return out, out, None, actuator_state
        if scenario.actuators is None:  # a user's limits: exceeded, by a ratio unknown
            return out.stages, out.stages[0], None, actuator_state
        limits = scenario.actuators.limits(torques.shape[-1], torques.dtype)
        ratio = jnp.max(jnp.abs(torques) / limits)  # 0 where the limits are inf
        # Counted at control instants only (a held command is not a new sample).
        saturated = (carry.step % every == 0, out.exceeded, ratio)
        return out.stages, out.stages[0], saturated, actuator_state

    def step(carry: SimCarry, scenario: Scenario, gains: Any) -> tuple[SimCarry, dict]:
        if controller.prepare is not None:
            gains = carry.control_gains
        state = carry.state
        dtype = state.q.dtype
        t = carry.step.astype(dtype) * jnp.asarray(config.dt, dtype)
        dt = jnp.asarray(config.dt, dtype)
        tick = Tick(step=carry.step, instant=carry.step // every)
        sensor, actuator = paths(scenario)
        torques, diagnostics, memory, seen, sensor_state = sense_and_control(
            sensor, carry, scenario, gains, t, tick
        )
        # The barrier keeps XLA from fusing the controller's arithmetic with what follows
        # it, which differs with and without actuators: "off" actuators (inf limits, zero
        # lag) then reproduce the paper's loop bit for bit, not only to rounding.
        torques = jax.lax.optimization_barrier(torques)
        drive, sampled, saturated, actuator_state = actuate(
            actuator, carry, torques, tick, scenario
        )
        pushes = None
        if scenario.push is not None:  # at RK4's stage instants: a known function of time
            pushes = tuple(push_at(scenario.push, s) for s in (t, t + dt / 2, t + dt))
        next_state = plant_step(
            model,
            state,
            drive,
            scenario.plant,
            dt,
            barrier=carry.step >= 0,  # unbatched and not a constant: see fusion_barrier
            push=pushes,
        )
        acc, keep = metrics_update(
            carry.metrics,
            t,
            state,
            sampled,
            diagnostics,
            next_state,
            scenario.reference.omega_d,
            config,
            saturated=saturated,
        )
        # A fallen run is frozen where it fell; a diverged one at its last finite state, so
        # NaN never enters the carry (or any other scenario's numbers under vmap).
        frozen = jax.tree_util.tree_map(
            lambda new, old: jnp.where(keep & carry.metrics.alive, new, old), next_state, state
        )
        new_carry = SimCarry(
            state=frozen,
            step=carry.step + 1,
            torques=torques,
            diagnostics=diagnostics,
            metrics=acc,
            control_gains=carry.control_gains,
            seen=seen,
            sensor_state=sensor_state,
            actuator_state=actuator_state,
            controller_state=memory,
        )
        commanded = None if actuator is None else torques
        record = _sample(t, carry, sampled, diagnostics, commanded, seen)
        if pushes is not None:
            record["push"] = pushes[0]
        return new_carry, record

    return Simulator(init=init, step=step)


def _path(
    given: PathChoice, scenario: Scenario, name: str, own: Stage | None, has: bool, what: str
) -> Stage | None:
    """The path `closed_loop` runs: the scenario's `own`, or the one `given`; a `Stage`
    given beside the scenario's own options (`has`, named `what`) is refused, since it
    would drop them silently."""
    if given is None:
        return own
    if isinstance(given, Stage):
        if has:
            raise ValueError(
                f"closed_loop: the {name} chain given replaces the scenario's {name} path, "
                f"but the run has {what}: put their stages in the chain (or pass a "
                f"function scenario -> Stage) and leave them out of the scenario and config"
            )
        return given
    return given(scenario)


def _sample(
    t: Array,
    carry: SimCarry,
    torques: Array,
    diagnostics: dict,
    commanded: Array | None,
    seen: ChairState | None,
) -> dict:
    """One step's sample of the trajectory (see `Simulator`): `commanded` where the
    scenario has actuators, `seen` where the controller reads a measurement."""
    state = carry.state
    record = {
        "t": t,
        "q": state.q,
        "dq": state.dq,
        "tau": torques,
        "power": torques * state.dq[1 : 1 + torques.shape[0]],
        "alive": carry.metrics.alive,
        **diagnostics,
    }
    if commanded is not None:
        record["tau_cmd"] = commanded
    if seen is not None:
        record["q_meas"], record["dq_meas"] = seen.q, seen.dq
    return record


class SimResult(NamedTuple):
    """What `simulate` returns: the metrics, the final state, and (if recorded) the trajectory.

    `trajectory` maps `t`, `q`, `dq`, `tau`, `power`, `alive` and the controller's
    diagnostics (e.g. `sigma1`) to arrays with one row per sample instant t_k = k dt,
    k = 0..N−1 (plus `tau_cmd`, `q_meas`, `dq_meas` where the realism options that make
    them are on, see `Simulator`); `tau` is the torque applied to the plant at t_k.
    `final_state` is the state at T.
    """

    metrics: Metrics
    final_state: ChairState
    trajectory: dict | None


def simulate(
    model: Model,
    controller: Controller,
    scenario: Scenario,
    gains: Any = None,
    config: SimConfig = SimConfig(),
    record: bool = True,
    *,
    sensor: PathChoice = None,
    actuator: PathChoice = None,
) -> SimResult:
    """Simulate one closed-loop run (pure; wrap in `jax.jit` / `jax.vmap` as needed).

    Arguments:
    - `model`: the plant model, e.g. `pendulum()`.
    - `controller`: e.g. `qsmc()`; its `model` must match.
    - `scenario`: initial state, plant and nominal parameters, reference, and the
      optional actuators and sensing (`make_scenario`).
    - `gains`: the controller's gains pytree; default the paper's.
    - `config`: horizon, step, control period, measurement delay and outcome thresholds
      (static).
    - `record`: keep the trajectory (True) or only the metrics (False: no per-step storage).
    - `sensor`, `actuator`: a user's own sensor and actuator paths (chains of stages), in
      place of the scenario's (`closed_loop`).

    Concrete inputs that are not a physical chair are refused (`ValueError` naming the
    field). Traced ones (under `jit` / `vmap`) cannot be: the metrics then say
    `invalid_input`, with every verdict false and every number NaN (`input_validity`); the
    trajectory and final state are what the arithmetic gave, and mean nothing.
    """
    check_argument_kinds(model=model, controller=controller)
    if gains is None:
        gains = controller.default_gains
    check_run_inputs(model, controller, scenario, gains)
    if not isinstance(config, SimConfig):
        raise ValueError(f"config: expected a SimConfig, got {type(config).__name__}")
    push = scenario.push
    if push is not None and is_concrete(push.duration) and is_concrete(push.force):
        check_push_timing(
            {"push_force": scenario.push.force, "push_duration": scenario.push.duration},
            config.dt,
        )
    gains = cast_floats(gains, scenario.initial.q.dtype)
    sim = closed_loop(model, controller, config, sensor=sensor, actuator=actuator)

    def body(carry: SimCarry, _: None) -> tuple[SimCarry, dict | None]:
        carry, rec = sim.step(carry, scenario, gains)
        return carry, (rec if record else None)

    carry, trajectory = jax.lax.scan(body, sim.init(scenario, gains), None, length=config.n_steps)
    invalid = ~input_validity(controller, scenario, gains, config)
    metrics = metrics_finalize(
        carry.metrics, carry.state, scenario.reference.omega_d, config, invalid=invalid
    )
    return SimResult(metrics=metrics, final_state=carry.state, trajectory=trajectory)
