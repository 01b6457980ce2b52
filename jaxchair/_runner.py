"""Running named scenarios from entry points (CLI, experiments): jit at the edge, NumPy out."""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._config import SimConfig
from ._controllers import DEFAULT_MODEL, get_controller
from ._metrics import metrics_to_python
from ._models import get_model
from ._params import TABLE_2, PhysicalParams
from ._realism import Actuators, Sensing
from ._simulate import make_scenario, simulate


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
    model_name: str, controller_name: str, motor_reaction: bool, config: SimConfig, record: bool
):
    model = get_model(model_name, motor_reaction=motor_reaction)
    controller = get_controller(controller_name)

    def run(scenario, gains):
        return simulate(model, controller, scenario, gains, config=config, record=record)

    return model, controller, jax.jit(run)


def resolve_pairing(model: str | None, controller: str | None) -> tuple[str, str]:
    """Fill in the default pairing (conventional+hsmc, pendulum+qsmc; SPEC "Names")."""
    if controller is None:
        controller = {"conventional": "hsmc", "pendulum": "qsmc", None: "qsmc"}.get(model)
        if controller is None:
            raise ValueError(f"unknown model {model!r}; choose conventional or pendulum")
    get_controller(controller)  # validates the name
    if model is None:
        model = DEFAULT_MODEL[controller]
    get_model(model)
    return model, controller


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
) -> RunResult:
    """Simulate one scenario by names and numbers; compiled once per (model, controller, config).

    Arguments mirror the CLI's `simulate`: pairing by name (default pairing filled in),
    SPEC's scenario inputs, the controller's gains pytree (default the paper's), the nominal
    parameters, plant-only perturbations, static config (control period, delay), the
    motor-reaction option, dtype, and the realism options `actuators` (torque limits, motor
    lag) and `sensing` (measurement noise), both off by default.
    """
    model, controller = resolve_pairing(model, controller)
    model_fn, controller_fn, run = _compiled(model, controller, motor_reaction, config, record)
    scenario = make_scenario(
        model_fn,
        theta_b0=theta_b0,
        omega_d=omega_d,
        delta_m_b=delta_m_b,
        nominal=nominal,
        plant_deltas=plant_deltas,
        dtype=dtype,
        actuators=actuators,
        sensing=sensing,
    )
    if gains is None:
        gains = controller_fn.default_gains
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
