"""LQR baseline: the nominal model linearized about upright motion at the reference speed.

Not in the paper: the linear-quadratic regulator a reviewer would ask HSMC and QSMC to
beat, on both models (`lqr_cm`, `lqr_pm`). Once per run (`Controller.prepare`) the nominal
model M̂ q̈ + Ĥ + Ĝ = Q (Eq. 2) is linearized by `jax.jacfwd` about the desired motion
θ_b = θ_p = 0, θ̇_w = ω_d; the continuous-time algebraic Riccati equation gives the gain K;
every control step is then the affine law

    u = u0 − K x̃,   x̃ = [θ_b, θ_w − θ_wd, (θ_p,) θ̇_b, θ̇_w − ω_d, (θ̇_p)],

with u0 the torque that holds the reference motion (zero for the paper's models, but
computed from the model, not assumed). x̃ is Eq. 5's e1..e4 plus the pendulum's angle and
rate; the wheel-angle error e3 is in it, as in the sliding-mode controllers, so the chair
also makes up the distance it lost while accelerating. The Q and R weights are the gains
(diagonal, positive): the gain-refinement tools tune them like any other gains, and
gradients flow through the Riccati solve (`jaxchair.control._riccati`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from jaxchair._pytree import as_dict, check_fields, pytree_dataclass
from jaxchair.control._base import Controller, register_controller, tracking_errors
from jaxchair.control._riccati import lqr_gain
from jaxchair.physics import ChairState, Model, PhysicalParams, Reference, desired_at, get_model

# How the default weights were chosen (both classes): only the ratios Q/R matter, so
# r_w = 1e-4 = 1 / (100 N·m)² (Bryson's rule: weight = 1 / acceptable excursion²) fixes the
# scale. The other weights came from a random search over log-weights (float64, dt 1 ms,
# T 20 s, nominal model as belief) minimizing Case 1 + Case 2 settling times plus Case 1's
# rms speed error, subject to: both cases balanced (SPEC), Case 1 max|θ_b| about HSMC's
# 0.27 rad or less, max|θ_p| ≤ 0.6 rad, peak|τ_w| ≤ 150 N·m, peak|τ_p| ≤ 50 N·m; then rounded. Measured with
# them (Case 1 / Case 2): CM max|θ_b| 0.265 / 0.137 rad, peak|τ_w| 69.7 / 42.5 N·m;
# PM max|θ_b| 0.201 / 0.101 rad, peak|τ_w| 101.8 / 50.9 N·m, peak|τ_p| 26.2 / 13.1 N·m.
# The small wheel-angle weights say "make up lost distance slowly": a larger one shortens
# the slow closed-loop pole but costs torque and pitch in the start-up transient.


# Field order = state order of x̃ (then inputs): the diagonal of Q, then of R.
_CM_WEIGHTS = ("q_theta_b", "q_theta_w", "q_dtheta_b", "q_dtheta_w", "r_w")
_PM_WEIGHTS = (
    "q_theta_b",
    "q_theta_w",
    "q_theta_p",
    "q_dtheta_b",
    "q_dtheta_w",
    "q_dtheta_p",
    "r_w",
    "r_p",
)


@pytree_dataclass
class LQRConventionalGains:
    """LQR weights for the conventional chair, state x̃ = [θ_b, θ_w − θ_wd, θ̇_b, θ̇_w − ω_d].

    Q = diag(q_theta_b, q_theta_w, q_dtheta_b, q_dtheta_w), R = r_w. The defaults are tuned
    on SPEC's two cases (docs/controllers.md says how); all weights must be > 0.

    Arguments:
    - `q_theta_b`: pitch (rad⁻²).
    - `q_theta_w`: wheel-angle error θ_w − ω_d t (rad⁻²).
    - `q_dtheta_b`: pitch rate ((rad/s)⁻²).
    - `q_dtheta_w`: wheel-speed error θ̇_w − ω_d ((rad/s)⁻²).
    - `r_w`: wheel torque τ_w ((N·m)⁻²).
    """

    q_theta_b: Any = 10.0
    q_theta_w: Any = 1e-4
    q_dtheta_b: Any = 20.0
    q_dtheta_w: Any = 0.015
    r_w: Any = 1e-4

    RULES: ClassVar[dict[str, str]] = dict.fromkeys(_CM_WEIGHTS, "positive")
    """Each weight's validation rule (`jaxchair._pytree.RULE_TESTS`): refused here when
    concrete, flagged in the run's `invalid_input` by `input_validity` when traced."""

    def __post_init__(self) -> None:
        check_fields(self, self.RULES)


@pytree_dataclass
class LQRPendulumGains:
    """LQR weights for the chair with the pendulum, x̃ = [θ_b, θ_w − θ_wd, θ_p, θ̇_b, θ̇_w − ω_d, θ̇_p].

    Q = diag(q_theta_b, q_theta_w, q_theta_p, q_dtheta_b, q_dtheta_w, q_dtheta_p),
    R = diag(r_w, r_p). The defaults are tuned on SPEC's two cases (docs/controllers.md
    says how); all weights must be > 0.

    Arguments:
    - `q_theta_b`: pitch (rad⁻²).
    - `q_theta_w`: wheel-angle error θ_w − ω_d t (rad⁻²).
    - `q_theta_p`: pendulum angle, relative to the body (rad⁻²).
    - `q_dtheta_b`: pitch rate ((rad/s)⁻²).
    - `q_dtheta_w`: wheel-speed error θ̇_w − ω_d ((rad/s)⁻²).
    - `q_dtheta_p`: pendulum rate ((rad/s)⁻²).
    - `r_w`: wheel torque τ_w ((N·m)⁻²).
    - `r_p`: pendulum torque τ_p ((N·m)⁻²).
    """

    q_theta_b: Any = 5.0
    q_theta_w: Any = 1e-6
    q_theta_p: Any = 0.1
    q_dtheta_b: Any = 0.2
    q_dtheta_w: Any = 0.002
    q_dtheta_p: Any = 0.05
    r_w: Any = 1e-4
    r_p: Any = 3e-5

    RULES: ClassVar[dict[str, str]] = dict.fromkeys(_PM_WEIGHTS, "positive")
    """Each weight's validation rule (`jaxchair._pytree.RULE_TESTS`): refused here when
    concrete, flagged in the run's `invalid_input` by `input_validity` when traced."""

    def __post_init__(self) -> None:
        check_fields(self, self.RULES)


@pytree_dataclass
class LQRPolicy:
    """What `prepare` makes of the weights: the affine law u = u0 − K x̃ and its cost.

    Arguments:
    - `feedback`: K = R⁻¹ Bᵀ P, shape (n_inputs, 2 n_dof).
    - `feedforward`: u0, the torques that hold the reference motion, shape (n_inputs,).
    - `cost_matrix`: P, the CARE solution; x̃ᵀ P x̃ is the linear model's cost-to-go.
    - `trim_acceleration`: q̈ of the believed model at the operating point under u0; zero
      when upright motion at ω_d is an equilibrium (see `linearize_upright`).
    """

    feedback: Any
    feedforward: Any
    cost_matrix: Any
    trim_acceleration: Any


class UprightLinearization(NamedTuple):
    """ẋ ≈ A (x − x0) + B (u − u0) about upright motion (`linearize_upright`).

    Fields: `a` (2n × 2n), `b` (2n × n_inputs), `u0` (n_inputs,), and `trim_acceleration`,
    q̈(x0, u0) (n,): zero where the operating point is an equilibrium.
    """

    a: Array
    b: Array
    u0: Array
    trim_acceleration: Array


def weight_matrices(gains: Any) -> tuple[Array, Array]:
    """(Q, R) as diagonal matrices from LQR gains, in the order of x̃ and of the inputs.

    Arguments:
    - `gains`: `LQRConventionalGains` or `LQRPendulumGains`.
    """
    values = as_dict(gains)
    q = jnp.stack([jnp.asarray(v) for k, v in values.items() if k.startswith("q_")])
    r = jnp.stack([jnp.asarray(v) for k, v in values.items() if k.startswith("r_")])
    return jnp.diag(q), jnp.diag(r)


def linearize_upright(
    model: Model, params: PhysicalParams, omega_d: Any, dtype: Any = None
) -> UprightLinearization:
    """(A, B, u0, q̈ at trim): `model` linearized by `jax.jacfwd` about upright motion at ω_d.

    The operating point is q = 0, q̇ = [0, ω_d(, 0)] with torques u0 that make q̈ = 0 there
    (the reference's θ̈_wd = 0). The acceleration (Eq. 7) is affine in the torques, so u0 is
    the least-squares solution of q̈(x0, u) = q̈(x0, 0) + (∂q̈/∂u) u = 0. It is exact where
    upright motion is an equilibrium: always for the paper's models (u0 = 0), and with axle
    friction b_w only when the model includes the motor reaction (u0 = [b_w ω_d, 0]);
    without it the friction's reaction on the body has no counter-torque, no u0 holds the
    body upright, and `trim_acceleration` says by how much the operating point misses. With
    x = [q, q̇] and ẋ = f(x, u) = [q̇, q̈(q, q̇, u)], A = ∂f/∂x and B = ∂f/∂u at (x0, u0).
    Nothing depends on θ_w (a cyclic coordinate), so A and B are also the matrices of the
    error x̃ = x − x_d(t): x̃̇ ≈ A x̃ + B (u − u0).

    Arguments:
    - `model`: the model the controller believes (`conventional()` or `pendulum()`).
    - `params`: its parameters (the nominal ones).
    - `omega_d`: reference wheel speed (rad/s).
    - `dtype`: floating dtype; default that of `params` and `omega_d`.
    """
    if dtype is None:
        dtype = jnp.result_type(*jax.tree_util.tree_leaves(params), omega_d, float)
    n = model.n_dof
    q0 = jnp.zeros(n, dtype=dtype)
    dq0 = q0.at[1].set(jnp.asarray(omega_d, dtype=dtype))
    x0 = jnp.concatenate([q0, dq0])

    def vector_field(x: Array, u: Array) -> Array:
        return jnp.concatenate([x[n:], model.acceleration(x[:n], x[n:], u, params)])

    zero_u = jnp.zeros(model.n_inputs, dtype=dtype)
    free_acc = model.acceleration(q0, dq0, zero_u, params)
    acc_per_torque = jax.jacfwd(lambda u: model.acceleration(q0, dq0, u, params))(zero_u)
    # Least squares by the normal equations (full column rank: each motor moves something),
    # not pinv's SVD, which can deadlock XLA:CPU with several host devices (see _riccati).
    u0 = -jnp.linalg.solve(acc_per_torque.T @ acc_per_torque, acc_per_torque.T @ free_acc)
    a, b = jax.jacfwd(vector_field, argnums=(0, 1))(x0, u0)
    return UprightLinearization(a, b, u0, free_acc + acc_per_torque @ u0)


def upright_policy(
    belief: Model,
    nominal: PhysicalParams,
    reference: Reference,
    gains: Any,
    augment: Callable[[Array, Array], tuple[Array, Array]] | None = None,
) -> LQRPolicy:
    """The LQR policy of `belief` linearized about upright motion at the reference speed.

    Shared by LQR and LQI (`jaxchair.control.lqi`): the weights' diagonal (`weight_matrices`)
    must follow the state order of the pair the CARE is solved for.

    Arguments:
    - `belief`: the model the controller believes.
    - `nominal`, `reference`: its parameters and the reference (`Controller.prepare`'s).
    - `gains`: the Q, R weights (an LQR or LQI gains class).
    - `augment`: `(A, B) -> (A', B')`, the pair the controller is designed on, made from
      `linearize_upright`'s (LQI: wheel angle dropped, speed integrator added); default
      `None`, the pair itself.
    """
    dtype = jnp.result_type(*jax.tree_util.tree_leaves((nominal, gains)), reference.omega_d, float)
    lin = linearize_upright(belief, nominal, reference.omega_d, dtype)
    a, b = (lin.a, lin.b) if augment is None else augment(lin.a, lin.b)
    q, r = weight_matrices(gains)
    k, p = lqr_gain(a, b, q.astype(dtype), r.astype(dtype))
    return LQRPolicy(
        feedback=k, feedforward=lin.u0, cost_matrix=p, trim_acceleration=lin.trim_acceleration
    )


def error_state(state: ChairState, t: Array, reference: Reference) -> Array:
    """x̃ = [θ_b, θ_w − θ_wd, (θ_p,) θ̇_b, θ̇_w − ω_d(, θ̇_p)]: Eq. 5's errors plus θ_p, θ̇_p."""
    e1, e2, e3, e4 = tracking_errors(state, desired_at(reference, t))
    pendulum = state.q.shape[0] == 3
    angles = [e1, e3] + ([state.q[2]] if pendulum else [])
    rates = [e2, e4] + ([state.dq[2]] if pendulum else [])
    return jnp.stack(angles + rates)


def _make_lqr(name: str, model_name: str, gains_type: type, motor_reaction: bool) -> Controller:
    belief = get_model(model_name, motor_reaction=motor_reaction)

    def prepare(nominal: PhysicalParams, reference: Reference, gains: Any) -> LQRPolicy:
        return upright_policy(belief, nominal, reference, gains)

    def control(
        state: ChairState,
        t: Array,
        reference: Reference,
        nominal: PhysicalParams,
        policy: LQRPolicy,
    ) -> tuple[Array, dict]:
        x_err = error_state(state, t, reference)
        torques = policy.feedforward - policy.feedback @ x_err
        return torques, {"cost_to_go": x_err @ policy.cost_matrix @ x_err}

    return Controller(
        name=name,
        model=model_name,
        gains_type=gains_type,
        control=control,
        diagnostic_names=("cost_to_go",),
        options={"motor_reaction": motor_reaction},
        prepare=prepare,
    )


@register_controller("lqr_cm", model="conventional")
def lqr_cm(motor_reaction: bool = False) -> Controller:
    """LQR of the conventional chair (one input, τ_w), about upright motion at ω_d.

    Arguments:
    - `motor_reaction`: whether the model the controller believes includes the wheel
      motor's reaction on the body (SPEC option; default no, like the paper's controllers).
    """
    return _make_lqr("lqr_cm", "conventional", LQRConventionalGains, motor_reaction)


@register_controller("lqr_pm", model="pendulum")
def lqr_pm(motor_reaction: bool = False) -> Controller:
    """LQR of the chair with the pendulum (inputs τ_w, τ_p), about upright motion at ω_d.

    Arguments:
    - `motor_reaction`: whether the model the controller believes includes the wheel
      motor's reaction on the body (SPEC option; default no, like the paper's controllers).
    """
    return _make_lqr("lqr_pm", "pendulum", LQRPendulumGains, motor_reaction)
