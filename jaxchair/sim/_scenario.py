"""One run's scenario: what defines it but the gains, how it is made, and its checks.

- `Scenario`: initial state, plant and nominal parameters, reference, and the realism
  objects (`None` where off); `make_scenario` makes one in the paper's terms;
  `PAPER_CASES`, Section 5's two.
- `cast_floats`, `run_dtype`: the run's dtype on every leaf.
- `check_argument_kinds`, `check_pairing`, `check_run_inputs`: the refusals of inputs of
  the wrong kind or shape, naming the argument.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxchair._pytree import as_dict, check_values, pytree_dataclass
from jaxchair.control import Controller
from jaxchair.physics import TABLE_2, ChairState, Model, PhysicalParams, Reference, perturbed
from jaxchair.sim._objects import Actuators, Push, Sensing


@pytree_dataclass
class Scenario:
    """Everything that defines one run except the gains: vmappable as a whole or in part.

    Arguments:
    - `initial`: the initial `ChairState`.
    - `plant`: the parameters the simulated chair really has.
    - `nominal`: the parameters the controller believes (SPEC: always Table 2 by default).
    - `reference`: the desired motion.
    - `actuators`: torque limits and motor lag (`Actuators`); `None` (default): the
      paper's unlimited, instant torque, and none of that code is compiled.
    - `sensing`: measurement noise (`Sensing`); `None` (default): perfect feedback.
    - `push`: pushes on the body (`Push`); `None` (default): none, and none compiled.
    """

    initial: ChairState
    plant: PhysicalParams
    nominal: PhysicalParams
    reference: Reference
    actuators: Actuators | None = None
    sensing: Sensing | None = None
    push: Push | None = None


PAPER_CASES: dict[int, dict[str, float]] = {
    1: {"theta_b0": 0.2, "omega_d": 20.0, "delta_m_b": 0.0},
    2: {"theta_b0": 0.1, "omega_d": 10.0, "delta_m_b": 20.0},
}
"""Section 5's two cases: initial pitch, desired wheel speed, body-mass uncertainty."""


FLOAT_DTYPES: tuple[str, ...] = ("float32", "float64")
"""The dtypes a run may compute in. float16 and bfloat16 are refused: a float16 step clock
t = k dt stops counting at k = 2048 (dt = 1 ms), and its 11-bit angles cannot tell a
balanced chair from one that is not."""


def run_dtype(dtype: Any = None) -> Any:
    """The floating dtype a run computes in, checked: `dtype` (default JAX's default float)
    must be float32 or float64, and float64 needs `jax_enable_x64` (without it JAX would
    compute in float32 and say nothing). Raises `ValueError` naming the problem."""
    if dtype is None:
        return jnp.dtype(jnp.result_type(float))
    try:
        resolved = jnp.dtype(dtype)
    except TypeError:
        raise ValueError(f"dtype: {dtype!r} is not a dtype; use float32 or float64") from None
    if resolved.name not in FLOAT_DTYPES:
        raise ValueError(
            f"dtype: {resolved.name} is not supported; use float32 or float64 (a float16 "
            "or integer clock cannot count a run's steps)"
        )
    if resolved.name == "float64" and not jax.config.jax_enable_x64:
        raise ValueError(
            'dtype: float64 needs jax.config.update("jax_enable_x64", True) before any '
            "computation; without it JAX computes in float32 (or ask for float32)"
        )
    return resolved


def check_argument_kinds(**arguments: Any) -> None:
    """Refuse, naming the argument and what to pass, a `model`, `controller` or `nominal`
    of the wrong kind (a name where an object is wanted, a dict of parameters, None)."""
    wanted = {
        "model": (Model, 'a Model, e.g. jaxchair.physics.get_model("pendulum") or pendulum()'),
        "controller": (
            Controller,
            'a Controller, e.g. jaxchair.control.get_controller("qsmc") or qsmc()',
        ),
        "nominal": (
            PhysicalParams,
            "PhysicalParams, e.g. TABLE_2.replace(m_b=50.0) or PhysicalParams(**values)",
        ),
    }
    for name, value in arguments.items():
        kind, hint = wanted[name]
        if not isinstance(value, kind):
            got = f"the string {value!r}" if isinstance(value, str) else type(value).__name__
            raise ValueError(f"{name}: expected {hint}; got {got}")


def _shape(value: Any) -> tuple[int, ...]:
    """The shape of a number, array or tracer (a tracer's is known while tracing)."""
    return tuple(value.shape) if isinstance(value, jax.Array) else np.shape(value)


def _check_scalars(values: dict[str, Any], where: str = "make_scenario") -> None:
    """Refuse a value that is not a scalar, naming it as `where.name`."""
    for name, value in values.items():
        if (shape := _shape(value)) != ():
            raise ValueError(
                f"{where}.{name}: one scenario takes a scalar, got shape {shape} "
                "(jax.vmap makes a batch: of make_scenario, or of simulate over scenarios)"
            )


def _check_pulses(push: Push, where: str = "make_scenario") -> None:
    """A push's fields are a number or a 1-D array of pulses, all of one length."""
    shapes = {}
    for name, value in as_dict(push).items():
        shape = _shape(value)
        if len(shape) > 1:
            raise ValueError(
                f"{where}.push.{name}: a number or a 1-D array of pulses, got shape "
                f"{shape} (jax.vmap makes a batch)"
            )
        if shape:
            shapes[name] = shape
    if len(set(shapes.values())) > 1:
        raise ValueError(
            f"{where}.push: its fields list one value per pulse; shapes "
            + ", ".join(f"{k} {v}" for k, v in shapes.items())
            + " differ"
        )


def _check_shapes(
    where: str,
    nominal: Any,
    actuators: Any,
    sensing: Any,
    push: Any,
    plant: dict[str, Any] | None = None,
) -> None:
    """One scenario's shapes: every parameter, limit and noise level a scalar, a push's
    fields pulses of one length. Shapes are static even under jit and vmap, and a batch
    inside one scenario would fail deep in JAX (or broadcast silently)."""
    if plant is not None:
        _check_scalars(plant, where)
    _check_scalars({f"nominal.{k}": v for k, v in as_dict(nominal).items()}, where)
    for name, value in (("actuators", actuators), ("sensing", sensing)):
        if value is not None:
            _check_scalars({f"{name}.{k}": v for k, v in as_dict(value).items()}, where)
    if push is not None:
        _check_pulses(push, where)


def cast_floats(tree: Any, dtype: Any) -> Any:
    """Cast every floating (or Python number) leaf of `tree` to `dtype` (keys and bools kept).

    JAX arrays and tracers become JAX arrays; Python and NumPy numbers become NumPy arrays
    of `dtype`, which stay concrete under `jit`, so the models can leave out the terms of
    a parameter that is zero (`jaxchair._xla.products.product`).
    """
    numpy_dtype = jax.dtypes.canonicalize_dtype(dtype)

    def cast(x: Any) -> Any:
        if isinstance(x, (bool, jnp.bool_)) or (hasattr(x, "dtype") and x.dtype == jnp.bool_):
            return x
        if hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            return x
        if isinstance(x, jax.Array):
            return jnp.asarray(x, dtype=dtype)
        return np.asarray(x, dtype=numpy_dtype)

    return jax.tree_util.tree_map(cast, tree)


def make_scenario(
    model: Model,
    theta_b0: Any = 0.2,
    omega_d: Any = 20.0,
    delta_m_b: Any = 0.0,
    nominal: PhysicalParams = TABLE_2,
    plant_deltas: dict[str, Any] | None = None,
    dtype: Any = None,
    actuators: Actuators | None = None,
    sensing: Sensing | None = None,
    push: Push | None = None,
) -> Scenario:
    """A scenario in the paper's terms: all initial values zero but θ_b0 (SPEC).

    Arguments:
    - `model`: the plant model (sets the number of coordinates).
    - `theta_b0`: initial pitch (rad).
    - `omega_d`: desired wheel speed (rad/s).
    - `delta_m_b`: body-mass uncertainty Δm_b (kg), plant only.
    - `nominal`: the controller's parameters (Table 2).
    - `plant_deltas`: further additive plant-only perturbations, e.g. `{"l": 0.05}` (a
      taller rider) or `{"b_w": 0.2}` (axle friction the controller does not know of).
    - `dtype`: floating dtype of every leaf, float32 or float64 (float64 needs
      `jax_enable_x64`); default JAX's default float dtype. float16, bfloat16 and integer
      dtypes are refused: a float16 step clock cannot even count a 20 s horizon's steps.
    - `actuators`: torque limits / motor lag (`Actuators`); default none (the paper).
    - `sensing`: measurement noise (`Sensing`); default none (the paper).
    - `push`: pushes on the body's CoG (`Push`); default none (the paper).

    Arguments may be tracers, so this composes with `jax.vmap`; every value is one
    scenario's (a scalar; a push's fields may list pulses), else it is refused, naming the
    field. Concrete non-physical values are refused; traced ones are flagged in the run's
    `invalid_input` (`input_validity`).
    """
    check_argument_kinds(model=model, nominal=nominal)
    for name, kind in (("actuators", Actuators), ("sensing", Sensing), ("push", Push)):
        value = {"actuators": actuators, "sensing": sensing, "push": push}[name]
        if value is not None and not isinstance(value, kind):
            raise ValueError(
                f"make_scenario.{name}: expected {kind.__name__} or None, got "
                f"{type(value).__name__}"
            )
    if plant_deltas is not None and not isinstance(plant_deltas, Mapping):
        raise ValueError(
            f"make_scenario.plant_deltas: expected a dict of parameter name -> change, got "
            f"{type(plant_deltas).__name__}"
        )
    inputs = {"theta_b0": theta_b0, "omega_d": omega_d, "delta_m_b": delta_m_b}
    check_values("make_scenario", inputs, dict.fromkeys(inputs, "finite"))
    deltas = dict(plant_deltas or {})
    _check_scalars(inputs)
    plant_values = {f"plant_deltas[{k!r}]": v for k, v in deltas.items()}
    _check_shapes("make_scenario", nominal, actuators, sensing, push, plant_values)
    dtype = run_dtype(dtype)
    deltas["m_b"] = deltas.get("m_b", 0.0) + delta_m_b
    plant = perturbed(nominal, **deltas)
    q0 = jnp.zeros(model.n_dof, dtype=dtype).at[0].set(theta_b0)
    scenario = Scenario(
        initial=ChairState(q=q0, dq=jnp.zeros(model.n_dof, dtype=dtype)),
        plant=plant,
        nominal=nominal,
        reference=Reference(omega_d=omega_d),
        actuators=actuators,
        sensing=sensing,
        push=push,
    )
    return cast_floats(scenario, dtype)


def check_pairing(model: Model, controller: Controller) -> None:
    """Refuse a controller driving a model its equations are not written for."""
    if controller.model != model.name:
        raise ValueError(
            f"controller {controller.name!r} is written for the {controller.model!r} model, "
            f"not {model.name!r}"
        )


def check_run_inputs(model: Model, controller: Controller, scenario: Any, gains: Any) -> None:
    """Refuse, naming the argument, gains or a scenario of the wrong kind for the run."""
    check_pairing(model, controller)
    if not isinstance(gains, controller.gains_type):
        raise ValueError(
            f"gains: controller {controller.name!r} takes {controller.gains_type.__name__}, "
            f"got {type(gains).__name__}"
        )
    if not isinstance(scenario, Scenario):
        raise ValueError(
            f"scenario: expected a Scenario (make_scenario), got {type(scenario).__name__}"
        )
    for name, kind in (
        ("plant", PhysicalParams),
        ("nominal", PhysicalParams),
        ("reference", Reference),
    ):
        if not isinstance(getattr(scenario, name), kind):
            raise ValueError(
                f"scenario.{name}: expected {kind.__name__}, got "
                f"{type(getattr(scenario, name)).__name__} (make it with make_scenario)"
            )
    n_dof = np.shape(scenario.initial.q)[-1:]
    if n_dof != (model.n_dof,):
        raise ValueError(
            f"scenario: its state has {n_dof[0] if n_dof else 0} coordinates, the "
            f"{model.name!r} model {model.n_dof}; make it with make_scenario(model, ...)"
        )
    for name in ("q", "dq"):
        if (shape := _shape(getattr(scenario.initial, name))) != (model.n_dof,):
            raise ValueError(
                f"scenario.initial.{name}: one scenario's state has shape ({model.n_dof},), "
                f"got {shape} (jax.vmap(simulate, in_axes=...) runs a batch)"
            )
    plant = {f"plant.{k}": v for k, v in as_dict(scenario.plant).items()}
    plant.update({f"reference.{k}": v for k, v in as_dict(scenario.reference).items()})
    _check_shapes(
        "scenario", scenario.nominal, scenario.actuators, scenario.sensing, scenario.push, plant
    )
