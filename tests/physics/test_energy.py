"""Energy bookkeeping of the plant integrator (`plant_step`, classical RK4).

With zero torques T + U is conserved, up to RK4's O(dt⁴) global error; with constant
torques the energy gained is exactly the work Q · Δq. The regime is the hanging chair
(θ_b near π is a stable equilibrium since U_b = m_b g l cos θ_b; the pendulum hangs when
θ_b + θ_p ≈ 2π), so the motion stays bounded and well resolved over the horizon.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxchair as jc

MODEL_NAMES = ["conventional", "pendulum"]
# Nonzero b and J_b so every term of the EOM takes part.
PARAMS = jc.TABLE_2.replace(b=0.1, J_b=0.3)
HORIZON = 2.0


def hanging_state(name):
    if name == "conventional":
        return jc.ChairState(q=jnp.array([np.pi - 0.6, 0.3]), dq=jnp.array([1.0, 2.0]))
    return jc.ChairState(
        q=jnp.array([np.pi - 0.5, 0.3, np.pi + 0.8]), dq=jnp.array([1.0, 2.0, -1.5])
    )


def energy_trace(model, state, torques, params, dt, n_steps):
    """Energies and states after each of `n_steps` RK4 steps of the plant alone."""

    def body(s, _):
        s = jc.sim.plant_step(model, s, torques, params, dt)
        return s, (jc.physics.total_energy(model, s, params), s)

    _, (energy, states) = jax.lax.scan(body, state, None, length=n_steps)
    return energy, states


@pytest.mark.slow
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_energy_conserved_to_fourth_order(name):
    model = jc.get_model(name)
    x0 = hanging_state(name)
    zeros = jnp.zeros(model.n_inputs)
    e0 = float(jc.physics.total_energy(model, x0, PARAMS))

    drifts = {}
    for dt in (2.5e-3, 1.25e-3):
        n = round(HORIZON / dt)
        run = jax.jit(lambda x, dt=dt, n=n: energy_trace(model, x, zeros, PARAMS, dt, n))
        energy, states = run(x0)
        drifts[dt] = float(jnp.max(jnp.abs(energy - e0)))
        # The motion really is a large, bounded swing (not a state at rest).
        theta_b = np.asarray(states.q[:, 0])
        assert np.ptp(theta_b) > 0.5
        assert np.all(np.abs(theta_b - np.pi) < 1.5)
        if name == "pendulum":
            assert np.ptp(np.asarray(states.q[:, 2])) > 0.5

    coarse, fine = drifts[2.5e-3], drifts[1.25e-3]
    # Conserved to RK4 accuracy (relative to |E| ≈ 1e2 J) ...
    assert fine / abs(e0) < 1e-10
    # ... and well above round-off, so the ratio below measures truncation error.
    assert fine / abs(e0) > 1e-13
    ratio = coarse / fine
    assert 10 < ratio < 22, f"energy drift ratio {ratio:.2f}: not fourth order"


@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("motor_reaction", [False, True])
def test_work_equals_energy_gain(name, motor_reaction):
    """Constant torques: E(T) − E(0) = Q · (q(T) − q(0)) (the work of a constant Q).

    With the motor reaction the wheel motor's power is τ_w (θ̇_w − θ̇_b), which is what
    Q = [−τ_w, τ_w(, τ_p)] gives; default Q = [0, τ_w(, τ_p)].
    """
    model = jc.get_model(name, motor_reaction=motor_reaction)
    x0 = hanging_state(name)
    torques = jnp.array([3.0, -0.5])[: model.n_inputs]
    dt, n = 1e-3, 500
    energy, states = jax.jit(lambda x: energy_trace(model, x, torques, PARAMS, dt, n))(x0)
    q_end = jax.tree_util.tree_map(lambda a: a[-1], states).q
    force = np.asarray(model.generalized_force(torques, PARAMS))
    work = float(force @ np.asarray(q_end - x0.q))
    gain = float(energy[-1] - jc.physics.total_energy(model, x0, PARAMS))
    assert abs(work) > 0.1  # the torques do real work
    np.testing.assert_allclose(gain, work, rtol=0, atol=1e-9)
    # The other reading of Q would get the energy wrong: the check is sharp.
    other = np.asarray(jc.get_model(name, not motor_reaction).generalized_force(torques, PARAMS))
    assert abs(float(other @ np.asarray(q_end - x0.q)) - gain) > 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_free_motion_without_gravity(name):
    """g = 0, no torque: T is conserved and so is the wheel-direction momentum ∂T/∂θ̇_w."""
    model = jc.get_model(name)
    params = PARAMS.replace(g=0.0)
    x0 = jc.ChairState(q=x0_q(name), dq=jnp.ones(model.n_dof) * 2.0)
    zeros = jnp.zeros(model.n_inputs)
    energy, states = jax.jit(lambda x: energy_trace(model, x, zeros, params, 1e-3, 1000))(x0)
    e0 = float(jc.physics.total_energy(model, x0, params))
    assert float(jnp.max(jnp.abs(energy - e0))) / e0 < 1e-10

    def momentum(q, dq):
        return jax.grad(model.kinetic_energy, argnums=1)(q, dq, params)[1]

    p_w = jax.vmap(momentum)(states.q, states.dq)
    np.testing.assert_allclose(p_w, momentum(x0.q, x0.dq), rtol=1e-10)


def x0_q(name):
    return jnp.array([0.4, 0.0]) if name == "conventional" else jnp.array([0.4, 0.0, -0.7])
