"""The closed loop's RK4 + zero-order hold against scipy's DOP853.

A recorded closed-loop run (Case 1, 1 s) is replayed open loop: scipy integrates the same
plant (the closed-form forward dynamics, evaluated numerically) interval by interval with
the recorded torque `tau[k]` held over [t_k, t_k + dt], at rtol = atol = 1e-12, and must
land on the recorded states.

Tolerance: RK4's global error is C dt⁴. At dt = 1 ms the measured worst deviation is
≈ 7e-9 (in θ̇_b, for HSMC; the open-loop replay of an inverted pendulum amplifies errors
by e^{√(g/l) t}), so 5e-8 leaves a margin of ~7×, while a mis-held torque (tau shifted
by one step) misses by 0.3–1. The second test confirms that the deviation is RK4's
truncation error: halving dt divides it by ≈ 16.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxchair as jc

from ..helpers import PAIRS

T, DT = 1.0, 1e-3
ATOL = 5e-8


@functools.cache
def recorded_case_1(model_name, controller_name):
    model, controller = jc.get_model(model_name), jc.get_controller(controller_name)
    scenario = jc.make_scenario(model, **jc.PAPER_CASES[1])
    config = jc.SimConfig(T=T, dt=DT)
    result = jax.jit(lambda s: jc.simulate(model, controller, s, config=config, record=True))(
        scenario
    )
    traj = jax.tree_util.tree_map(np.asarray, result.trajectory)
    final = np.concatenate([np.asarray(result.final_state.q), np.asarray(result.final_state.dq)])
    states = np.vstack([np.concatenate([traj["q"], traj["dq"]], axis=1), final])
    reference = scipy_replay(model, scenario.plant, traj, states[0])
    return model, scenario, traj, states, reference


def scipy_replay(model, plant, traj, x0):
    """DOP853 over each [t_k, t_k + dt] with tau[k] held; the state carried across."""
    n = model.n_dof

    @jax.jit
    def rhs(x, tau):
        state = jc.ChairState(q=x[:n], dq=x[n:])
        return jnp.concatenate([x[n:], jc.physics.forward_dynamics(model, state, tau, plant)])

    x = np.asarray(x0, dtype=np.float64)
    out = [x]
    for k in range(len(traj["t"])):
        tau = jnp.asarray(traj["tau"][k])
        t0 = float(traj["t"][k])
        sol = solve_ivp(
            lambda t, y, tau=tau: np.asarray(rhs(y, tau)),
            (t0, t0 + DT),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        assert sol.success
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name"), PAIRS)
def test_rk4_zoh_matches_dop853(model_name, controller_name):
    model, scenario, traj, states, reference = recorded_case_1(model_name, controller_name)
    np.testing.assert_allclose(traj["t"], np.arange(round(T / DT)) * DT, rtol=0, atol=1e-12)
    assert np.all(traj["alive"])
    # The replay is meaningful: the torques vary and the state moves substantially.
    assert np.ptp(traj["tau"][:, 0]) > 10.0
    assert np.ptp(states[:, 0]) > 0.05 and np.ptp(states[:, 1]) > 1.0

    err = np.abs(reference - states)
    assert np.max(err) < ATOL, f"max |RK4 − DOP853| = {np.max(err):.2e}"

    # A torque held one step late is far outside the tolerance (the check is sharp).
    shifted = dict(traj, tau=np.vstack([traj["tau"][:1], traj["tau"][:-1]]))
    late = scipy_replay(model, scenario.plant, shifted, states[0])
    assert np.max(np.abs(late - states)) > 100 * ATOL


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name"), PAIRS)
def test_rk4_replay_converges_at_fourth_order(model_name, controller_name):
    """Replaying the held torques with RK4 at dt and dt/2: error ratio ≈ 2⁴ vs DOP853."""
    model, scenario, traj, states, reference = recorded_case_1(model_name, controller_name)
    taus = jnp.asarray(traj["tau"])
    x0 = jc.ChairState(
        q=jnp.asarray(states[0, : model.n_dof]), dq=jnp.asarray(states[0, model.n_dof :])
    )

    @jax.jit
    def replay(x0, taus):
        def body(x, tau):
            half = jc.sim.plant_step(model, x, tau, scenario.plant, DT / 2)
            fine = jc.sim.plant_step(model, half, tau, scenario.plant, DT / 2)
            return fine, jnp.concatenate([fine.q, fine.dq])

        return jax.lax.scan(body, x0, taus)[1]

    fine = np.vstack([states[:1], np.asarray(replay(x0, taus))])
    err_coarse = np.max(np.abs(states - reference))
    err_fine = np.max(np.abs(fine - reference))
    ratio = err_coarse / err_fine
    assert 10 < ratio < 22, f"RK4 error ratio {ratio:.2f} (coarse {err_coarse:.2e})"
