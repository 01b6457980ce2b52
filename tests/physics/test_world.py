"""The world beyond the paper (SPEC, "Beyond the paper"): slope, lean and pushes.

- The push's generalized forces (from the position Jacobian) against the same force
  written by hand as Q = F ∂x_b/∂q.
- Work–energy balance on a slope with a push: the work of the motors and the push equals
  the change of T + U (no friction) to RK4 accuracy, and with friction the difference is
  the friction's (negative) work.
- Zero slope and lean leave the closed forms' expressions as the paper's (same numbers).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxchair as jc

from ..helpers import random_params, random_states

MODEL_NAMES = ["conventional", "pendulum"]


def body_x_by_hand(name, q, p):
    """∂x_b/∂q written out: x_b = r θ_w cos α + l sin(θ_b + δ) (SPEC)."""
    grad = [p.l * jnp.cos(q[0] + p.lean), p.r * jnp.cos(p.slope)]
    if name == "pendulum":
        grad.append(jnp.zeros_like(q[0]))
    return jnp.stack(grad)


@pytest.mark.slow
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_push_force_equals_its_generalized_forces_by_hand(name):
    model = jc.get_model(name)
    rng = np.random.default_rng(5)
    params = random_params(rng, 16, world=True)
    q, dq = random_states(rng, model.n_dof, 16)
    force = jnp.asarray(rng.normal(0.0, 80.0, 16))
    tau = jnp.asarray(rng.normal(0.0, 20.0, (16, model.n_inputs)))

    @jax.vmap
    def both(q, dq, tau, f, p):
        by_hand = f * body_x_by_hand(name, q, p)
        pushed = jc.physics.push_force(model, q, f, p)
        state = jc.ChairState(q=q, dq=dq)
        mass = model.dynamics_terms(q, dq, p)[0]
        # A constant push is the same as its generalized forces added by hand to Q.
        with_push = jc.physics.forward_dynamics(model, state, tau, p, external=pushed)
        free = jc.physics.forward_dynamics(model, state, tau, p)
        return pushed, by_hand, mass @ (with_push - free)

    pushed, by_hand, mass_times_change = both(jnp.asarray(q), jnp.asarray(dq), tau, force, params)
    np.testing.assert_allclose(pushed, by_hand, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mass_times_change, by_hand, rtol=1e-9, atol=1e-9)


def pushed_trace(model, x0, torques, params, force, dt, n):
    """RK4 steps under held torques and a constant push; energies and work per step."""

    def body(carry, _):
        s, work = carry
        stage = (force, force, force)
        s_next = jc.sim.plant_step(model, s, torques, params, dt, push=stage)
        return (s_next, work), (jc.physics.total_energy(model, s_next, params), s_next)

    (_, _), (energy, states) = jax.lax.scan(body, (x0, 0.0), None, length=n)
    return energy, states


@pytest.mark.slow
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_work_energy_balance_with_slope_and_push(name):
    """Constant torques and a constant push on a 0.08 rad slope, no friction: the energy
    gained is the motors' work Q · Δq plus the push's F Δx_b, to RK4 accuracy."""
    model = jc.get_model(name)
    params = jc.TABLE_2.replace(b=0.1, J_b=0.3, slope=0.08, lean=0.1)
    n_dof = model.n_dof
    q0 = jnp.array([np.pi - 0.5, 0.3, np.pi + 0.8][:n_dof])
    x0 = jc.ChairState(q=q0, dq=jnp.array([1.0, 2.0, -1.5][:n_dof]))
    torques = jnp.array([3.0, -0.5])[: model.n_inputs]
    force, dt, n = 40.0, 1e-3, 500
    energy, states = jax.jit(lambda x: pushed_trace(model, x, torques, params, force, dt, n))(x0)
    q_end = states.q[-1]
    motors = float(np.asarray(model.generalized_force(torques, params)) @ np.asarray(q_end - q0))
    x_b = [float(model.positions(q, params)["body"][0]) for q in (q0, q_end)]
    push = force * (x_b[1] - x_b[0])
    gain = float(energy[-1] - jc.physics.total_energy(model, x0, params))
    assert abs(push) > 0.1 and abs(motors) > 0.1  # both do real work
    assert abs(float(energy[-1] - energy[0])) > 1.0  # and the energy really changes
    np.testing.assert_allclose(gain, motors + push, rtol=0, atol=1e-8)
    # Leaving the climb out of U would break the balance: the check sees the slope.
    flat = params.replace(slope=0.0)
    flat_u = jax.vmap(lambda s: jc.physics.total_energy(model, s, flat))(states)
    assert np.max(np.abs(np.asarray(flat_u) - np.asarray(energy))) > 1.0


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_friction_is_the_gap_in_the_balance(name):
    """With axle friction the balance misses by the friction's work −∫ b_w (θ̇_w − θ̇_b)² dt
    (integrated by the trapezoid rule on RK4's states: to O(dt²))."""
    model = jc.get_model(name)
    params = jc.TABLE_2.replace(slope=-0.05, b_w=0.4)
    n_dof = model.n_dof
    q0 = jnp.array([np.pi - 0.5, 0.3, np.pi + 0.8][:n_dof])
    x0 = jc.ChairState(q=q0, dq=jnp.array([1.0, 2.0, -1.5][:n_dof]))
    torques = jnp.zeros(model.n_inputs)
    force, dt, n = -30.0, 1e-3, 1000
    energy, states = jax.jit(lambda x: pushed_trace(model, x, torques, params, force, dt, n))(x0)
    rel = np.concatenate([[x0.dq[1] - x0.dq[0]], np.asarray(states.dq[:, 1] - states.dq[:, 0])])
    loss = float(np.sum(0.5 * (rel[1:] ** 2 + rel[:-1] ** 2)) * dt) * 0.4
    x_b = [float(model.positions(q, params)["body"][0]) for q in (q0, states.q[-1])]
    push = force * (x_b[1] - x_b[0])
    gain = float(energy[-1] - jc.physics.total_energy(model, x0, params))
    assert loss > 0.1
    np.testing.assert_allclose(gain, push - loss, rtol=1e-4)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_zero_slope_and_lean_traced_or_known(name):
    """Known zeros leave the slope's and lean's terms out (the paper's expressions: the
    goldens hold them bit for bit); traced zeros keep them, and agree to rounding."""
    model = jc.get_model(name)
    rng = np.random.default_rng(9)
    q, dq = (jnp.asarray(a) for a in random_states(rng, model.n_dof, 64))
    tau = jnp.asarray(rng.normal(0.0, 50.0, (64, model.n_inputs)))
    table = jc.sim.cast_floats(jc.TABLE_2, jnp.float64)
    flat = jc.physics._params.flat_world(table, jnp.float64)

    def acc(p):
        return np.asarray(
            jax.jit(jax.vmap(model.acceleration, in_axes=(0, 0, 0, None)))(q, dq, tau, p)
        )

    known = np.asarray(
        jax.jit(jax.vmap(lambda q, dq, t: model.acceleration(q, dq, t, flat)))(q, dq, tau)
    )
    np.testing.assert_allclose(acc(table), known, rtol=1e-12, atol=1e-12)
    # The slope really enters: a small one changes the numbers.
    assert np.max(np.abs(acc(table.replace(slope=1e-3)) - known)) > 1e-4
