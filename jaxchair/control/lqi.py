"""LQI: LQR with integral action, on both chairs (not in the paper).

Like the LQR baselines (`jaxchair.control.lqr`, whose linearization and Riccati solve this
reuses), the nominal model is linearized once per run about upright motion at ω_d; the
design pair is then augmented with the controller's own integrator state

    z = ∫ (θ̇_w − ω_d) dt,   x_I = [θ_b, (θ_p,) θ̇_b, θ̇_w − ω_d, (θ̇_p,) z],

and every control instant applies u = u0 − K x_I. The chair with the pendulum has a second
input, so it also integrates the pitch, z_b = ∫ θ_b dt (last in x_I): on a ramp the climbing
torque's reaction must be held by something, and without z_b the body settles leaning by
about the slope, outside SPEC's balanced band; with it the pendulum's offset holds it and
the body returns upright. The conventional chair has no such freedom: it must lean to climb.
The wheel-angle error e3 (Eq. 5) is left out: with θ_w(0) = θ_wd(0) it equals z, and the pair with both would not be stabilizable.
z is integrated from the readings the controller gets, at its own control instants (the
controller state keeps z and the time of the last call; `Controller.init_state`), so it
sees measurement noise and delay as the rest of the law does, and holds the commanded speed
against a constant disturbance the model does not know of (a ramp, a heavier rider).
"""

from __future__ import annotations

import functools
from typing import Any, ClassVar

import jax.numpy as jnp
from jax import Array

from jaxchair._pytree import check_fields, pytree_dataclass
from jaxchair.control._base import Controller, register_controller, tracking_errors
from jaxchair.control.lqr import LQRPolicy, upright_policy
from jaxchair.physics import ChairState, PhysicalParams, Reference, desired_at, get_model

# How the default weights were chosen (both chairs): r_w = 1e-4 = 1 / (100 N·m)² fixes the
# scale (Bryson's rule, as for LQR); the others came from a random search over log-weights
# (float64, dt 1 ms, T 20 s; three rounds, each about the last round's best) minimizing
# Case 1 + Case 2 settling, ramp settling and the largest final speed error, subject to
# Case 1, Case 2 and a 0.083 rad ramp (up and down, ω_d 4 rad/s, Δm_b 0 and +20 kg) all
# tracking, peak|τ_w| ≤ 150 N·m, peak|τ_p| ≤ 50 N·m, max|θ_p| ≤ 0.6 rad; then rounded.
# The pendulum chair's were then re-tuned by CMA-ES (`jaxchair tune`, tracking verdict) on
# issue 25's real-world box, where the first search's amplified sensor noise; q_zb added
# and all rounded. docs/controllers.md ("LQI") has the searches and the numbers.

# Field order = state order of x_I (then inputs): the diagonal of Q, then of R.
_CM_WEIGHTS = ("q_theta_b", "q_dtheta_b", "q_dtheta_w", "q_z", "r_w")
_PM_WEIGHTS = (
    "q_theta_b",
    "q_theta_p",
    "q_dtheta_b",
    "q_dtheta_w",
    "q_dtheta_p",
    "q_z",
    "q_zb",
    "r_w",
    "r_p",
)


@pytree_dataclass
class LQIConventionalGains:
    """LQI weights for the conventional chair, x_I = [θ_b, θ̇_b, θ̇_w − ω_d, z].

    Q = diag(q_theta_b, q_dtheta_b, q_dtheta_w, q_z), R = r_w; z = ∫ (θ̇_w − ω_d) dt. The
    defaults are tuned on SPEC's two cases and a ramp (docs/controllers.md says how); all
    weights must be > 0.

    Arguments:
    - `q_theta_b`: pitch (rad⁻²).
    - `q_dtheta_b`: pitch rate ((rad/s)⁻²).
    - `q_dtheta_w`: wheel-speed error θ̇_w − ω_d ((rad/s)⁻²).
    - `q_z`: the speed error's integral z (rad⁻²).
    - `r_w`: wheel torque τ_w ((N·m)⁻²).
    """

    q_theta_b: Any = 1.0
    q_dtheta_b: Any = 2.0
    q_dtheta_w: Any = 1e-3
    q_z: Any = 1e-4
    r_w: Any = 1e-4

    RULES: ClassVar[dict[str, str]] = dict.fromkeys(_CM_WEIGHTS, "positive")
    """Each weight's validation rule (`jaxchair._pytree.RULE_TESTS`): refused here when
    concrete, flagged in the run's `invalid_input` by `input_validity` when traced."""

    def __post_init__(self) -> None:
        check_fields(self, self.RULES)


@pytree_dataclass
class LQIPendulumGains:
    """LQI weights for the chair with the pendulum,
    x_I = [θ_b, θ_p, θ̇_b, θ̇_w − ω_d, θ̇_p, z, z_b].

    Q = diag(q_theta_b, q_theta_p, q_dtheta_b, q_dtheta_w, q_dtheta_p, q_z, q_zb),
    R = diag(r_w, r_p); z = ∫ (θ̇_w − ω_d) dt, z_b = ∫ θ_b dt. The defaults are tuned on
    issue 25's real-world box and checked on SPEC's two cases and a ramp
    (docs/controllers.md says how); all weights must be > 0.

    Arguments:
    - `q_theta_b`: pitch (rad⁻²).
    - `q_theta_p`: pendulum angle, relative to the body (rad⁻²).
    - `q_dtheta_b`: pitch rate ((rad/s)⁻²).
    - `q_dtheta_w`: wheel-speed error θ̇_w − ω_d ((rad/s)⁻²).
    - `q_dtheta_p`: pendulum rate ((rad/s)⁻²).
    - `q_z`: the speed error's integral z (rad⁻²).
    - `q_zb`: the pitch's integral z_b ((rad·s)⁻²).
    - `r_w`: wheel torque τ_w ((N·m)⁻²).
    - `r_p`: pendulum torque τ_p ((N·m)⁻²).
    """

    q_theta_b: Any = 3.8
    q_theta_p: Any = 1.4
    q_dtheta_b: Any = 0.24
    q_dtheta_w: Any = 3.3e-4
    q_dtheta_p: Any = 0.075
    q_z: Any = 2.3e-4
    q_zb: Any = 0.3
    r_w: Any = 1.6e-4
    r_p: Any = 1.1e-3

    RULES: ClassVar[dict[str, str]] = dict.fromkeys(_PM_WEIGHTS, "positive")
    """Each weight's validation rule (`jaxchair._pytree.RULE_TESTS`): refused here when
    concrete, flagged in the run's `invalid_input` by `input_validity` when traced."""

    def __post_init__(self) -> None:
        check_fields(self, self.RULES)


@pytree_dataclass
class LQIState:
    """The LQI controller's memory (`Controller.init_state`).

    Arguments:
    - `speed_integral`: z = ∫ (θ̇_w − ω_d) dt up to the last control instant (rad).
    - `t_prev`: the time of the last control instant (s); z's next increment spans from it.
    - `pitch_integral`: z_b = ∫ θ_b dt (rad·s), the chair with the pendulum's; `None` for
      the conventional chair.
    """

    speed_integral: Any
    t_prev: Any
    pitch_integral: Any = None


def augment_integrator(a: Array, b: Array, pitch: bool = False) -> tuple[Array, Array]:
    """(A_I, B_I): the pair of x_I from `linearize_upright`'s pair of x = [q, q̇].

    The wheel angle θ_w (index 1) is dropped: nothing depends on it (a cyclic coordinate),
    so its column of A is zero and the rest is a closed system. ż = θ̇_w − ω_d appends one
    row (and a zero column): A_I = [[A_r, 0], [e_wᵀ, 0]], B_I = [[B_r], [0]]; with `pitch`,
    ż_b = θ_b a second one.

    Arguments:
    - `a`: A, (2n × 2n), n = 2 or 3.
    - `b`: B, (2n × n_inputs).
    - `pitch`: also integrate the pitch (the chair with the pendulum's LQI).
    """
    n = a.shape[0] // 2
    keep = jnp.array([0, *range(2, 2 * n)])
    a_r, b_r = a[keep][:, keep], b[keep]
    rows = [jnp.zeros(2 * n - 1, a.dtype).at[n].set(1)]  # θ̇_w is x_r[n]
    if pitch:
        rows.append(jnp.zeros(2 * n - 1, a.dtype).at[0].set(1))  # θ_b is x_r[0]
    c = jnp.stack(rows)
    m = c.shape[0]
    a_i = jnp.block([[a_r, jnp.zeros((2 * n - 1, m), a.dtype)], [c, jnp.zeros((m, m), a.dtype)]])
    b_i = jnp.concatenate([b_r, jnp.zeros((m, b.shape[1]), b.dtype)])
    return a_i, b_i


def integral_state(
    state: ChairState, t: Array, reference: Reference, z: Array, z_b: Array | None = None
) -> Array:
    """x_I = [θ_b, (θ_p,) θ̇_b, θ̇_w − ω_d, (θ̇_p,) z(, z_b)] from a reading and the integrals."""
    e1, e2, _, e4 = tracking_errors(state, desired_at(reference, t))
    pendulum = state.q.shape[0] == 3
    angles = [e1] + ([state.q[2]] if pendulum else [])
    rates = [e2, e4] + ([state.dq[2]] if pendulum else [])
    integrals = [z] + ([] if z_b is None else [z_b])
    return jnp.stack(angles + rates + [jnp.asarray(v, e1.dtype) for v in integrals])


def _make_lqi(name: str, model_name: str, gains_type: type, motor_reaction: bool) -> Controller:
    belief = get_model(model_name, motor_reaction=motor_reaction)
    pitch = model_name == "pendulum"  # two inputs: the body can be held upright on a ramp
    augment = functools.partial(augment_integrator, pitch=pitch)

    def prepare(nominal: PhysicalParams, reference: Reference, gains: Any) -> LQRPolicy:
        return upright_policy(belief, nominal, reference, gains, augment=augment)

    def init_state(
        measured: ChairState, nominal: PhysicalParams, reference: Reference, policy: LQRPolicy
    ) -> LQIState:
        zero = jnp.zeros_like(measured.q[0])
        # Runs start at t = 0.
        return LQIState(speed_integral=zero, t_prev=zero, pitch_integral=zero if pitch else None)

    def control(
        state: ChairState,
        t: Array,
        reference: Reference,
        nominal: PhysicalParams,
        policy: LQRPolicy,
        memory: LQIState,
    ) -> tuple[Array, dict, LQIState]:
        e1, _, _, e4 = tracking_errors(state, desired_at(reference, t))
        # Backward Euler over the control period: this reading's error over [t_prev, t]
        # (zero at the first instant, t = t_prev = 0).
        period = t - memory.t_prev
        z = memory.speed_integral + period * e4
        z_b = None if memory.pitch_integral is None else memory.pitch_integral + period * e1
        x = integral_state(state, t, reference, z, z_b)
        torques = policy.feedforward - policy.feedback @ x
        diagnostics = {"cost_to_go": x @ policy.cost_matrix @ x, "speed_integral": z}
        new = LQIState(speed_integral=z, t_prev=t + jnp.zeros_like(z), pitch_integral=z_b)
        return torques, diagnostics, new

    return Controller(
        name=name,
        model=model_name,
        gains_type=gains_type,
        control=control,
        diagnostic_names=("cost_to_go", "speed_integral"),
        options={"motor_reaction": motor_reaction},
        prepare=prepare,
        init_state=init_state,
    )


@register_controller("lqi_cm", model="conventional")
def lqi_cm(motor_reaction: bool = False) -> Controller:
    """LQI of the conventional chair (one input, τ_w): LQR plus a wheel-speed integrator.

    Arguments:
    - `motor_reaction`: whether the model the controller believes includes the wheel
      motor's reaction on the body (SPEC option; default no, like the paper's controllers).
    """
    return _make_lqi("lqi_cm", "conventional", LQIConventionalGains, motor_reaction)


@register_controller("lqi_pm", model="pendulum")
def lqi_pm(motor_reaction: bool = False) -> Controller:
    """LQI of the chair with the pendulum (inputs τ_w, τ_p): LQR plus integrators of the
    wheel-speed error and of the pitch.

    Arguments:
    - `motor_reaction`: whether the model the controller believes includes the wheel
      motor's reaction on the body (SPEC option; default no, like the paper's controllers).
    """
    return _make_lqi("lqi_pm", "pendulum", LQIPendulumGains, motor_reaction)
