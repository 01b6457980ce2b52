"""Running named scenarios from entry points (CLI, experiments): jit at the edge, NumPy out."""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxchair.control import DEFAULT_MODEL, get_controller
from jaxchair.physics import TABLE_2, PhysicalParams, flat_world, get_model, is_flat
from jaxchair.sim import (
    Actuators,
    Push,
    Realism,
    Sensing,
    SimConfig,
    build_run,
    check_pairing,
    make_scenario,
    metrics_to_python,
    simulate,
)


@dataclasses.dataclass
class RunResult:
    """One run as plain data: inputs, SPEC metrics, and (if recorded) the trajectory."""

    model: str
    controller: str
    inputs: dict[str, float]
    metrics: dict[str, Any]
    trajectory: dict[str, np.ndarray] | None
    final_state: Any


@functools.lru_cache(maxsize=32)
def _compiled(
    model_name: str,
    controller_name: str,
    motor_reaction: bool,
    config: SimConfig,
    record: bool,
    flat: bool = True,
):
    model = get_model(model_name, motor_reaction=motor_reaction)
    controller = get_controller(controller_name)

    def run(scenario, gains):
        if flat:  # the paper's ground: its terms stay out of the compiled run
            dtype = scenario.initial.q.dtype
            scenario = dataclasses.replace(
                scenario,
                plant=flat_world(scenario.plant, dtype),
                nominal=flat_world(scenario.nominal, dtype),
            )
        return simulate(model, controller, scenario, gains, config=config, record=record)

    return model, controller, jax.jit(run)


def resolve_pairing(model: str | None, controller: str | None) -> tuple[str, str]:
    """Fill in the default pairing (conventional+hsmc, pendulum+qsmc; SPEC "Names")."""
    if controller is None:
        controller = {"conventional": "hsmc", "pendulum": "qsmc", None: "qsmc"}.get(model)
        if controller is None:
            raise ValueError(f"unknown model {model!r}; choose conventional or pendulum")
    controller_fn = get_controller(controller)  # validates the name
    if model is None:
        model = DEFAULT_MODEL[controller]
    check_pairing(get_model(model), controller_fn)
    return model, controller


def _prepared(
    model: str,
    controller: str,
    inputs: dict[str, Any],
    gains: Any,
    options: dict[str, Any],
    config: SimConfig,
    realism: Realism,
    dtype: Any,
    record: bool,
) -> tuple[Any, Any, Any]:
    """The compiled run, its scenario and its gains (default the paper's).

    The scenario is `build_run`'s of `realism`, unless `options` hold a caller's own
    `actuators`, `sensing` or `push` objects: those are its choice of stages, taken as
    given (`make_scenario`)."""
    model_fn = get_model(model, motor_reaction=realism.motor_reaction)
    controller_fn = get_controller(controller)
    objects = {k: v for k, v in options.items() if k in _OBJECTS and v is not None}
    if objects:
        nominal = options.get("nominal", TABLE_2)
        deltas = dict(realism.plant_deltas) or None
        scenario = make_scenario(
            model_fn, **inputs, nominal=nominal, plant_deltas=deltas, dtype=dtype, **objects
        )
        gains = controller_fn.default_gains if gains is None else gains
    else:
        scenario, gains, _ = build_run(
            model_fn,
            controller_fn,
            inputs,
            realism,
            config,
            nominal=options.get("nominal", TABLE_2),
            gains=gains,
            dtype=dtype,
        )
    flat = is_flat(scenario.plant) and is_flat(scenario.nominal)
    model_fn, controller_fn, run = _compiled(
        model, controller, realism.motor_reaction, config, record, flat
    )
    return run, scenario, gains


_OBJECTS = ("actuators", "sensing", "push")


def _realism(
    realism: Realism | None, plant_deltas: dict[str, float] | None, motor_reaction: bool
) -> Realism:
    """`realism`, or the one the older keywords make (plant changes, motor reaction)."""
    if realism is None:
        return Realism(plant_deltas=dict(plant_deltas or {}), motor_reaction=motor_reaction)
    if plant_deltas or motor_reaction:
        raise ValueError(
            "run_scenario: give plant_deltas and motor_reaction in realism, not beside it"
        )
    return realism


def run_memory_bytes(
    model: str,
    controller: str,
    config: SimConfig,
    *,
    record: bool,
    dtype: Any = jnp.float64,
    motor_reaction: bool = False,
    actuators: Actuators | None = None,
    sensing: Sensing | None = None,
    realism: Realism | None = None,
) -> int:
    """Bytes a `run_scenario` call holds at once, found by tracing it (`jax.eval_shape`:
    nothing is allocated or compiled): the trajectory if recorded, and the buffer of
    delayed measurements."""
    run, scenario, gains = _prepared(
        model,
        controller,
        {},
        None,
        dict(actuators=actuators, sensing=sensing),
        config,
        _realism(realism, None, motor_reaction),
        dtype,
        record,
    )
    shapes = jax.eval_shape(run, scenario, gains)
    leaves = jax.tree_util.tree_leaves(shapes.trajectory) if record else []
    trajectory = sum(int(np.prod(x.shape)) * x.dtype.itemsize for x in leaves)
    n_dof = scenario.initial.q.shape[-1]
    return trajectory + config.delay_buffer_bytes(n_dof, jnp.dtype(dtype).itemsize)


def run_scenario(
    model: str | None = None,
    controller: str | None = None,
    theta_b0: float = 0.2,
    omega_d: float = 20.0,
    delta_m_b: float = 0.0,
    gains: Any = None,
    nominal: PhysicalParams = TABLE_2,
    plant_deltas: dict[str, float] | None = None,
    config: SimConfig = SimConfig(),
    motor_reaction: bool = False,
    dtype: Any = jnp.float64,
    record: bool = True,
    actuators: Actuators | None = None,
    sensing: Sensing | None = None,
    push: Push | None = None,
    realism: Realism | None = None,
) -> RunResult:
    """Simulate one scenario by names and numbers; compiled once per (model, controller, config).

    Arguments mirror the CLI's `simulate`: pairing by name (default pairing filled in),
    SPEC's scenario inputs, the controller's gains pytree (default the paper's), the nominal
    parameters, plant-only perturbations, static config (control period, delay), the
    motor-reaction option, dtype, and the realism options `actuators` (torque limits, motor
    lag), `sensing` (measurement noise) and `push` (pushes on the body), all off by
    default. Or, instead of these objects, `plant_deltas` and `motor_reaction`, the
    options by name: `realism` (`Realism`), which `jaxchair.sim.build_run` turns into
    the scenario and its stages, as the sweep engine does.
    """
    model, controller = resolve_pairing(model, controller)
    if realism is not None and any(v is not None for v in (actuators, sensing, push)):
        raise ValueError("run_scenario: give the realism options by name or as objects, not both")
    realism = _realism(realism, plant_deltas, motor_reaction)
    run, scenario, gains = _prepared(
        model,
        controller,
        dict(theta_b0=theta_b0, omega_d=omega_d, delta_m_b=delta_m_b),
        gains,
        dict(nominal=nominal, actuators=actuators, sensing=sensing, push=push),
        config,
        realism,
        dtype,
        record,
    )
    result = run(scenario, gains)
    trajectory = None
    if record:
        trajectory = {k: np.asarray(v) for k, v in result.trajectory.items()}
    return RunResult(
        model=model,
        controller=controller,
        inputs={"theta_b0": theta_b0, "omega_d": omega_d, "delta_m_b": delta_m_b},
        metrics=metrics_to_python(result.metrics),
        trajectory=trajectory,
        final_state=jax.tree_util.tree_map(np.asarray, result.final_state),
    )
