"""The controller interface and registry.

A controller is a `Controller`: a NamedTuple holding one pure function

    control(state, t, reference, nominal_params, gains) -> (torques, diagnostics)

plus what a caller needs to drive it (its gains type with paper defaults, the model its
equations are written for). A controller with memory (an integrator, a filter) also has
`init_state`; its `control` then takes and returns its state (see `Controller`). Adding a controller is one new module in this package that
calls `register_controller` with a factory, imported by the package's `__init__`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax.numpy as jnp
from jax import Array

from jaxchair.physics import ChairState, PhysicalParams, Reference

ControlFn = Callable[..., tuple]
"""`control(state, t, reference, nominal, gains[, controller_state])`: see `Controller`."""
InitStateFn = Callable[[ChairState, PhysicalParams, Reference, Any], Any]
"""`init_state(measured_state, nominal, reference, control_gains) -> controller_state`."""


class Controller(NamedTuple):
    """A feedback law and what is needed to run it.

    Fields:
    - `name`: registry name, e.g. `"hsmc"`.
    - `model`: name of the model its nominal equations describe (and the plant it drives).
    - `gains_type`: the gains pytree class; `gains_type()` gives the paper's gains.
    - `control(state, t, reference, nominal, gains) -> (torques, diagnostics)`: the law.
      `torques` has the model's `n_inputs` entries ([τ_w] or [τ_w, τ_p]); `diagnostics` is
      a dict of scalars (sliding surfaces, determinants) recorded with trajectories.
    - `diagnostic_names`: the keys of `diagnostics`.
    - `options`: the factory's keyword arguments, for the record.
    - `prepare(nominal, reference, gains) -> control_gains`: optional work done once per run
      before the first control call (e.g. LQR's Riccati solve); `control` then receives its
      result in place of `gains`. `None`: `control` receives `gains` as given.
    - `init_state(measured_state, nominal, reference, control_gains) -> controller_state`:
      optional, for a controller with memory (e.g. LQI's integrator). `None` (HSMC, QSMC,
      LQR): `control` is the stateless law above. Set: the law is
      `control(state, t, reference, nominal, gains, controller_state) -> (torques,
      diagnostics, new_controller_state)`, the state a pytree of fixed structure, shapes
      and dtypes. The closed loop makes it once per run from the first reading
      (`control_gains` is `prepare`'s output where there is one, else the gains), carries
      it (`jaxchair.sim.SimCarry.controller_state`) and replaces it at control instants
      only, holding it in between like the torques. The control period is not passed: a
      controller that integrates keeps the time of its last call in its state (the run
      starts at t = 0).
    """

    name: str
    model: str
    gains_type: type
    control: ControlFn
    diagnostic_names: tuple[str, ...]
    options: dict = {}
    prepare: Callable[[PhysicalParams, Reference, Any], Any] | None = None
    init_state: InitStateFn | None = None

    @property
    def stateful(self) -> bool:
        """Whether `control` takes and returns a controller state (`init_state` is set)."""
        return self.init_state is not None

    @property
    def default_gains(self) -> Any:
        return self.gains_type()

    def make_gains(self, **values: float) -> Any:
        """Gains from keyword values (missing ones take the paper's), validated."""
        names = self.gain_names
        unknown = set(values) - set(names)
        if unknown:
            raise ValueError(
                f"unknown gain(s) {sorted(unknown)} for controller {self.name!r}; "
                f"known: {list(names)}"
            )
        return self.gains_type(**values)

    @property
    def gain_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(self.gains_type))


CONTROLLERS: dict[str, Callable[..., Controller]] = {}
"""Controller factories by registry name, filled by `register_controller`."""
DEFAULT_MODEL: dict[str, str] = {}
"""Each registered controller's model (its plant by default), by controller name."""


def register_controller(name: str, model: str) -> Callable[[Callable[..., Controller]], Any]:
    """Decorator: register a controller factory under `name` (default plant `model`)."""

    def wrap(factory: Callable[..., Controller]) -> Callable[..., Controller]:
        CONTROLLERS[name] = factory
        DEFAULT_MODEL[name] = model
        return factory

    return wrap


def get_controller(name: str, **options: Any) -> Controller:
    """Controller by registry name, e.g. `get_controller("qsmc")`."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose one of {sorted(CONTROLLERS)}")
    return CONTROLLERS[name](**options)


def tracking_errors(state: ChairState, desired: Any) -> tuple[Array, Array, Array, Array]:
    """e1..e4 of Eq. 5: pitch, pitch rate, wheel angle and wheel speed errors."""
    return (
        state.q[0] - desired.theta_b,
        state.dq[0] - desired.dtheta_b,
        state.q[1] - desired.theta_w,
        state.dq[1] - desired.dtheta_w,
    )


def smooth_sign(width: float) -> Callable[[Array], Array]:
    """A differentiable stand-in for sign(): tanh(s / width). An option, never a default."""
    if not width > 0:
        raise ValueError(f"smooth_sign: width must be > 0, got {width!r}")
    return lambda s: jnp.tanh(s / width)
