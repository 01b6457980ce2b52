"""Physical parameters (Table 2), nominal vs. plant, and the speed reference."""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from jaxchair._pytree import check_fields, is_concrete, pytree_dataclass

# Field name -> validation rule. Masses and the wheel radius must be positive; inertias and
# lengths may be zero (the paper's J_b = 0 and b = 0); gravity may be zero (free motion).
_PARAM_RULES = {
    "m_w": "positive",
    "m_b": "positive",
    "m_p": "positive",
    "J_w": "nonnegative",
    "J_b": "nonnegative",
    "J_p": "nonnegative",
    "r": "positive",
    "l": "nonnegative",
    "l_p": "nonnegative",
    "b": "nonnegative",
    "g": "nonnegative",
    "b_w": "nonnegative",
    "b_p": "nonnegative",
    "slope": "angle",
    "lean": "angle",
}

PARAM_UNITS = {
    "m_w": "kg",
    "m_b": "kg",
    "m_p": "kg",
    "J_w": "kg m^2",
    "J_b": "kg m^2",
    "J_p": "kg m^2",
    "r": "m",
    "l": "m",
    "l_p": "m",
    "b": "m",
    "g": "m/s^2",
    "b_w": "N m s/rad",
    "b_p": "N m s/rad",
    "slope": "rad",
    "lean": "rad",
}
"""Each physical parameter's unit, as written in datasets (UDUNITS)."""


@pytree_dataclass
class PhysicalParams:
    """Physical parameters of the wheelchair (SI units); defaults are the paper's Table 2.

    Arguments:
    - `m_w`: mass of each wheel.
    - `m_b`: mass of the body (seat and rider); Table 2 gives the nominal m̂_b = 48 kg.
    - `m_p`: mass of the pendulum-like movable mechanism.
    - `J_w`, `J_b`, `J_p`: moments of inertia of each wheel, the body and the pendulum,
      about their centres of gravity.
    - `r`: wheel radius.
    - `l`: distance from the axle O to the body's CoG.
    - `l_p`: the paper's l', length of the pendulum rod.
    - `b`: distance from O to the pendulum joint P.
    - `g`: gravitational acceleration.
    - `b_w`: viscous friction of the wheel axle (both wheels together), on the wheels'
      velocity relative to the body, θ̇_w − θ̇_b: torque −b_w (θ̇_w − θ̇_b) on the wheels and
      its reaction on the body. Not in the paper (default 0).
    - `b_p`: viscous friction of the pendulum joint P, on θ̇_p (already relative to the
      body): torque −b_p θ̇_p on the pendulum and its reaction on the body. Default 0.
      (Not to be confused with `b`, Table 2's distance OP.)
    - `slope`: the ground's inclination α (rad, |α| < π/2): it rises by α in the +θ_w
      direction, the wheel centre moving along r θ_w (cos α, sin α) (SPEC, "Beyond the
      paper"). θ_b stays measured from the true vertical. Not in the paper (default 0).
    - `lean`: the rider's lean δ (rad, |δ| < π/2): the body's CoG sits at angle θ_b + δ
      from the vertical, l from the axle, while the pendulum's joint stays on the body's
      axis θ_b. Not in the paper (default 0).

    Any field may be a 1-D array (a batch, e.g. for `jax.vmap`); all batched fields share
    one shape. Non-physical values raise `ValueError` naming the field.
    """

    m_w: Any = 16.0
    m_b: Any = 48.0
    m_p: Any = 15.45
    J_w: Any = 0.64
    J_b: Any = 0.0
    J_p: Any = 0.19
    r: Any = 0.26
    l: Any = 0.3  # noqa: E741 - the paper's symbol
    l_p: Any = 0.2
    b: Any = 0.0
    g: Any = 9.81
    b_w: Any = 0.0
    b_p: Any = 0.0
    slope: Any = 0.0
    lean: Any = 0.0

    RULES: ClassVar[dict[str, str]] = _PARAM_RULES
    """Each field's validation rule (`jaxchair._pytree.RULE_TESTS`): refused here when
    concrete, flagged in the run's `invalid_input` by `input_validity` when traced."""

    def __post_init__(self) -> None:
        check_fields(self, self.RULES)

    def replace(self, **changes: Any) -> PhysicalParams:
        """A copy with some fields changed (validated like a new instance)."""
        unknown = set(changes) - set(_PARAM_RULES)
        if unknown:
            raise ValueError(
                f"unknown physical parameter(s) {sorted(unknown)}; known: {list(_PARAM_RULES)}"
            )
        return dataclasses.replace(self, **changes)


PARAM_NAMES: tuple[str, ...] = tuple(_PARAM_RULES)
"""The `PhysicalParams` field names, the names `--param` and sweep axes use."""
TABLE_2 = PhysicalParams()
"""The paper's Table 2, the nominal model every controller uses by default."""


WORLD_PARAMS: tuple[str, ...] = ("slope", "lean")
"""The parameters of the world beyond the paper (SPEC): zero on the paper's flat ground."""


def is_flat(params: PhysicalParams) -> bool:
    """Whether `params` has a concrete zero slope and lean (the paper's world)."""
    values = [getattr(params, name) for name in WORLD_PARAMS]
    return all(is_concrete(v) and np.all(np.asarray(v) == 0) for v in values)


def flat_world(params: PhysicalParams, dtype: Any) -> PhysicalParams:
    """`params` with slope and lean as concrete zeros of `dtype` (NumPy, not traced), so
    that a compiled run leaves their terms out and computes the paper's expressions, bit
    for bit, even where the other parameters are traced (`jaxchair._xla.products`)."""
    zero = np.zeros((), dtype=jax.dtypes.canonicalize_dtype(dtype))
    return dataclasses.replace(params, **dict.fromkeys(WORLD_PARAMS, zero))


def perturbed(nominal: PhysicalParams, **deltas: Any) -> PhysicalParams:
    """The plant: `nominal` with additive perturbations, e.g. `perturbed(p, m_b=20.0)`.

    Arguments:
    - `nominal`: the parameters the controller believes.
    - `**deltas`: parameter name -> additive change (the paper's Δm_b is `m_b=...`).

    The controller keeps using `nominal`; only the plant sees the change (SPEC,
    "Uncertainty"). Works on tracers, so it can sit inside `jax.vmap`.
    """
    unknown = set(deltas) - set(PARAM_NAMES)
    if unknown:
        raise ValueError(
            f"unknown physical parameter(s) {sorted(unknown)}; known: {list(PARAM_NAMES)}"
        )
    return dataclasses.replace(nominal, **{k: getattr(nominal, k) + v for k, v in deltas.items()})


@pytree_dataclass
class Reference:
    """The desired motion (Section 5): upright body, constant wheel speed.

    θ_bd = θ̇_bd = θ̈_bd = 0; θ_wd = θ_w0d + ω_d t, θ̇_wd = ω_d, θ̈_wd = 0.

    Arguments:
    - `omega_d`: desired wheel angular velocity ω_d (rad/s).
    - `theta_w0`: desired wheel angle at t = 0 (rad).
    """

    omega_d: Any = 20.0
    theta_w0: Any = 0.0

    RULES: ClassVar[dict[str, str]] = {"omega_d": "finite", "theta_w0": "finite"}
    """Each field's validation rule (`jaxchair._pytree.RULE_TESTS`)."""

    def __post_init__(self) -> None:
        check_fields(self, self.RULES)


@pytree_dataclass
class Desired:
    """Desired values of the tracked coordinates at one instant (Eq. 5's e1..e4)."""

    theta_b: Any
    dtheta_b: Any
    ddtheta_b: Any
    theta_w: Any
    dtheta_w: Any
    ddtheta_w: Any


def desired_at(reference: Reference, t: Any) -> Desired:
    """Evaluate the reference of Section 5 at time `t`."""
    t = jnp.asarray(t)
    zero = jnp.zeros_like(t)
    omega = jnp.asarray(reference.omega_d, dtype=t.dtype)
    return Desired(
        theta_b=zero,
        dtheta_b=zero,
        ddtheta_b=zero,
        theta_w=reference.theta_w0 + omega * t,
        dtheta_w=omega + zero,
        ddtheta_w=zero,
    )
