"""The LQR baseline (`lqr_cm`, `lqr_pm`) and its differentiable Riccati solver.

The CARE solver is checked against scipy (a test-only dependency) and its derivatives
against central finite differences; the linearization against finite differences of the
model; the closed loop for stability (eigenvalues) and for balance on SPEC's Case 1.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jaxchair as jc
from jaxchair._pytree import as_dict
from jaxchair.control._riccati import lqr_gain, solve_continuous_are, solve_lyapunov
from jaxchair.control.lqr import error_state, linearize_upright, weight_matrices
from jaxchair.io._files import load_gains, save_gains

from ..helpers import random_params

# The tests that linearize the chair, differentiate or simulate are `slow`; the Riccati
# solver on small random systems, the registry and the gains files run in the quick loop.

LQR = [("lqr_cm", "conventional"), ("lqr_pm", "pendulum")]
IDS = ["lqr_cm", "lqr_pm"]
CONFIG = jc.SimConfig(T=20.0, dt=1e-3)


# Cached so that each jitted function below compiles once per controller (eagerly, the
# jacfwd linearization alone dispatches hundreds of small ops).
@functools.cache
def setup(controller_name, model_name):
    return jc.get_controller(controller_name), jc.get_model(model_name)


@functools.cache
def jitted_linearize(model_name, motor_reaction=False):
    model = jc.get_model(model_name, motor_reaction=motor_reaction)
    return jax.jit(lambda params, omega_d: linearize_upright(model, params, omega_d))


@functools.cache
def jitted_prepare(controller_name):
    return jax.jit(jc.get_controller(controller_name).prepare)


solve_care = jax.jit(solve_continuous_are)


def random_weights(controller, rng, spread=1.5):
    """Gains with every weight the default's times 10^U(−spread, spread)."""
    values = {
        k: float(v) * 10 ** rng.uniform(-spread, spread)
        for k, v in as_dict(controller.default_gains).items()
    }
    return controller.make_gains(**values)


def chair_system(model, gains, omega_d=20.0, nominal=jc.TABLE_2):
    a, b, _, _ = jitted_linearize(model.name)(nominal, omega_d)
    q, r = weight_matrices(gains)
    return np.asarray(a), np.asarray(b), np.asarray(q), np.asarray(r)


def random_system(rng, n, m):
    """A random (generically controllable, often unstable) system with PD weights."""
    a = rng.normal(size=(n, n))
    b = rng.normal(size=(n, m))
    c = rng.normal(size=(n, n))
    d = rng.normal(size=(m, m))
    return a, b, c @ c.T + 0.1 * np.eye(n), d @ d.T + 0.5 * np.eye(m)


def care_residual(a, b, q, r, p):
    return a.T @ p + p @ a - p @ b @ np.linalg.solve(r, b.T) @ p + q


# --- the Riccati solver ----------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(("controller_name", "model_name"), LQR, ids=IDS)
@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_care_matches_scipy_on_the_chair(controller_name, model_name, seed):
    controller, model = setup(controller_name, model_name)
    gains = (
        controller.default_gains
        if seed is None
        else random_weights(controller, np.random.default_rng(seed))
    )
    a, b, q, r = chair_system(model, gains)
    expected = scipy.linalg.solve_continuous_are(a, b, q, r)
    p = np.asarray(solve_care(a, b, q, r))
    assert p.dtype == np.float64
    scale = np.max(np.abs(expected))
    np.testing.assert_allclose(p, expected, rtol=0, atol=1e-10 * scale)
    np.testing.assert_array_equal(p, p.T)
    assert np.max(np.abs(care_residual(a, b, q, r, p))) < 1e-9 * scale * np.linalg.norm(a)


# Two sizes in the quick loop; each further size compiles the solver again (`slow`).
@pytest.mark.parametrize(
    ("n", "m"),
    [(1, 1), pytest.param(2, 1, marks=pytest.mark.slow), (4, 2)]
    + [pytest.param(6, m, marks=pytest.mark.slow) for m in (2, 3)],
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_care_matches_scipy_on_random_systems(n, m, seed):
    a, b, q, r = random_system(np.random.default_rng(100 * n + 10 * m + seed), n, m)
    expected = scipy.linalg.solve_continuous_are(a, b, q, r)
    p = np.asarray(solve_care(a, b, q, r))
    np.testing.assert_allclose(p, expected, rtol=0, atol=1e-10 * np.max(np.abs(expected)))
    k = np.linalg.solve(r, b.T @ p)
    assert np.all(np.linalg.eigvals(a - b @ k).real < 0)


@pytest.mark.slow
def test_care_keeps_the_callers_dtype():
    a, b, q, r = random_system(np.random.default_rng(7), 4, 2)
    args = [jnp.asarray(x, dtype=jnp.float32) for x in (a, b, q, r)]
    p = solve_care(*args)
    k, _ = jax.jit(lqr_gain)(*args)
    assert p.dtype == jnp.float32 and k.dtype == jnp.float32
    expected = scipy.linalg.solve_continuous_are(a, b, q, r)
    np.testing.assert_allclose(p, expected, rtol=0, atol=1e-4 * np.max(np.abs(expected)))


@pytest.mark.slow
def test_care_under_vmap_matches_one_by_one():
    systems = [random_system(np.random.default_rng(s), 4, 2) for s in range(5)]
    stacked = [np.stack(x) for x in zip(*systems, strict=True)]
    batched = np.asarray(jax.jit(jax.vmap(solve_continuous_are))(*stacked))
    for i, system in enumerate(systems):
        np.testing.assert_allclose(
            batched[i], scipy.linalg.solve_continuous_are(*system), rtol=1e-9, atol=1e-12
        )


def test_lyapunov_solve():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 5)) - 4 * np.eye(5)
    c = rng.normal(size=(5, 5))
    x = np.asarray(solve_lyapunov(a, c))
    np.testing.assert_allclose(a.T @ x + x @ a + c, 0.0, atol=1e-12)
    np.testing.assert_allclose(x, scipy.linalg.solve_continuous_lyapunov(a.T, -c), atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize(("controller_name", "model_name"), LQR, ids=IDS)
def test_gain_gradient_matches_finite_differences(controller_name, model_name):
    """jax.grad of a scalar of K w.r.t. the Q and R weights vs central differences."""
    controller, model = setup(controller_name, model_name)
    a, b, _, _ = chair_system(model, controller.default_gains)
    weights = np.array([float(v) for v in as_dict(controller.default_gains).values()])
    n_x = a.shape[0]
    probe = np.random.default_rng(0).normal(size=(b.shape[1], n_x))

    def objective(w):
        k, _ = lqr_gain(a, b, jnp.diag(w[:n_x]), jnp.diag(w[n_x:]))
        return jnp.sum(probe * k)

    # One program gives the gradient and the differences' values (no second compile).
    run = jax.jit(jax.value_and_grad(objective))
    grad = np.asarray(run(jnp.asarray(weights))[1])

    def f(w):
        return run(jnp.asarray(w))[0]

    fd = np.empty_like(weights)
    for i, step in enumerate(1e-5 * weights):
        up, down = weights.copy(), weights.copy()
        up[i] += step
        down[i] -= step
        fd[i] = (float(f(up)) - float(f(down))) / (2 * step)
    # Compared as sensitivities to relative changes w ∂/∂w (the weights span 7 decades).
    assert np.all(np.isfinite(grad))
    sensitivity, sensitivity_fd = grad * weights, fd * weights
    assert np.max(np.abs(sensitivity)) > 1e-3
    np.testing.assert_allclose(
        sensitivity, sensitivity_fd, rtol=1e-6, atol=1e-8 * np.max(np.abs(sensitivity_fd))
    )


@pytest.mark.slow
def test_care_derivatives_in_every_argument_match_finite_differences():
    """Forward mode (the custom JVP) vs central differences of scipy; reverse mode its transpose."""
    rng = np.random.default_rng(11)
    primals = random_system(rng, 4, 2)
    q_half, r_half = rng.normal(size=(4, 4)), rng.normal(size=(2, 2))
    tangents = (
        rng.normal(size=(4, 4)),
        rng.normal(size=(4, 2)),
        q_half + q_half.T,
        r_half + r_half.T,
    )
    _, p_dot = jax.jit(lambda x, dx: jax.jvp(solve_continuous_are, x, dx))(primals, tangents)
    h = 1e-6

    def at(step):
        return scipy.linalg.solve_continuous_are(
            *[x + step * dx for x, dx in zip(primals, tangents, strict=True)]
        )

    fd = (at(h) - at(-h)) / (2 * h)
    np.testing.assert_allclose(p_dot, fd, rtol=0, atol=1e-6 * np.max(np.abs(fd)))
    cotangent = rng.normal(size=(4, 4))
    grads = jax.jit(
        jax.grad(lambda *x: jnp.sum(cotangent * solve_continuous_are(*x)), argnums=(0, 1, 2, 3))
    )(*primals)
    pairing = sum(float(np.sum(g * t)) for g, t in zip(grads, tangents, strict=True))
    assert pairing == pytest.approx(float(np.sum(cotangent * np.asarray(p_dot))), rel=1e-9)


# --- linearization and the control law ---------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(("controller_name", "model_name"), LQR, ids=IDS)
@pytest.mark.parametrize("variant", ["table2", "random", "motor_reaction"])
def test_linearization_matches_finite_differences(controller_name, model_name, variant):
    motor_reaction = variant == "motor_reaction"
    model = jc.get_model(model_name, motor_reaction=motor_reaction)
    params = random_params(np.random.default_rng(5)) if variant == "random" else jc.TABLE_2
    omega_d = 13.0
    linearize = jitted_linearize(model_name, motor_reaction)
    a, b, u0, trim_acceleration = (np.asarray(x) for x in linearize(params, omega_d))
    n = model.n_dof
    x0 = np.zeros(2 * n)
    x0[n + 1] = omega_d

    def f(x, u):
        acc = model.acceleration(jnp.asarray(x[:n]), jnp.asarray(x[n:]), jnp.asarray(u), params)
        return np.concatenate([x[n:], np.asarray(acc)])

    np.testing.assert_allclose(f(x0, u0)[n:], 0.0, atol=1e-12)  # u0 holds q̈ = 0 there
    np.testing.assert_allclose(trim_acceleration, 0.0, atol=1e-12)
    h = 1e-6
    a_fd = np.stack([(f(x0 + h * e, u0) - f(x0 - h * e, u0)) / (2 * h) for e in np.eye(2 * n)], 1)
    eye_u = np.eye(model.n_inputs)
    b_fd = np.stack([(f(x0, u0 + h * e) - f(x0, u0 - h * e)) / (2 * h) for e in eye_u], 1)
    np.testing.assert_allclose(a, a_fd, rtol=1e-7, atol=1e-7 * np.max(np.abs(a)))
    np.testing.assert_allclose(b, b_fd, rtol=1e-7, atol=1e-7 * np.max(np.abs(b)))
    assert np.max(np.abs(np.linalg.eigvals(a).real)) > 1.0  # upright is unstable open-loop
    # The wheel motor's reaction reaches θ̈_b through B exactly when the option is on.
    plain_b = np.asarray(jitted_linearize(model_name)(params, omega_d)[1])
    assert (variant == "motor_reaction") == (not np.allclose(b, plain_b))


@pytest.mark.slow
@pytest.mark.parametrize(("controller_name", "model_name"), LQR, ids=IDS)
@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_closed_loop_linearization_is_stable(controller_name, model_name, seed):
    """All eigenvalues of A − B K in the left half-plane (default and random weights)."""
    controller, model = setup(controller_name, model_name)
    rng = np.random.default_rng(seed)
    gains = controller.default_gains if seed is None else random_weights(controller, rng)
    nominal = jc.TABLE_2 if seed is None else random_params(rng)
    omega_d = 20.0 if seed is None else float(rng.uniform(-25.0, 25.0))
    policy = jitted_prepare(controller_name)(nominal, jc.Reference(omega_d=omega_d), gains)
    a, b, _, _ = jitted_linearize(model_name)(nominal, omega_d)
    closed = np.asarray(a) - np.asarray(b) @ np.asarray(policy.feedback)
    assert np.max(np.linalg.eigvals(closed).real) < -1e-3
    assert np.max(np.linalg.eigvals(np.asarray(a)).real) > 1.0
    np.testing.assert_allclose(policy.feedforward, 0.0, atol=1e-12)
    np.testing.assert_allclose(policy.trim_acceleration, 0.0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.skipif("b_w" not in jc.physics.PARAM_NAMES, reason="the model has no axle friction")
@pytest.mark.parametrize(("controller_name", "model_name"), LQR, ids=IDS)
def test_feedforward_holds_the_speed_against_axle_friction(controller_name, model_name):
    """With friction b_w the reference needs torque u0 = [b_w ω_d(, 0)], computed from the
    model; that holds the body upright only if the motor's reaction reaches the body."""
    omega_d, b_w = 20.0, 2.0
    nominal = jc.TABLE_2.replace(b_w=b_w)
    with_reaction = jitted_linearize(model_name, True)(nominal, omega_d)
    expected = np.zeros(jc.get_model(model_name).n_inputs)
    expected[0] = b_w * omega_d
    np.testing.assert_allclose(with_reaction.u0, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(with_reaction.trim_acceleration, 0.0, atol=1e-12)
    without = jitted_linearize(model_name)(nominal, omega_d)
    assert np.max(np.abs(np.asarray(without.trim_acceleration))) > 1.0  # flagged, not hidden


@pytest.mark.slow
@pytest.mark.parametrize(("controller_name", "model_name"), LQR, ids=IDS)
def test_control_law_is_affine_state_feedback(controller_name, model_name):
    controller, model = setup(controller_name, model_name)
    n = model.n_dof
    rng = np.random.default_rng(2)
    q, dq = rng.normal(size=n), rng.normal(size=n)
    t, omega_d = 1.7, 12.0
    reference = jc.Reference(omega_d=omega_d, theta_w0=0.3)
    policy = jitted_prepare(controller_name)(jc.TABLE_2, reference, controller.default_gains)
    state = jc.ChairState(q=jnp.asarray(q), dq=jnp.asarray(dq))
    control = jax.jit(controller.control)
    torques, diagnostics = control(state, jnp.asarray(t), reference, jc.TABLE_2, policy)
    x_err = np.concatenate([[q[0], q[1] - 0.3 - omega_d * t], q[2:], [dq[0], dq[1] - omega_d]])
    x_err = np.concatenate([x_err, dq[2:]])
    np.testing.assert_allclose(error_state(state, jnp.asarray(t), reference), x_err, atol=1e-14)
    k, p = np.asarray(policy.feedback), np.asarray(policy.cost_matrix)
    np.testing.assert_allclose(torques, -k @ x_err, rtol=1e-12)
    assert set(diagnostics) == set(controller.diagnostic_names)
    assert float(diagnostics["cost_to_go"]) == pytest.approx(x_err @ p @ x_err, rel=1e-12)
    assert torques.shape == (model.n_inputs,)


# --- closed-loop runs ----------------------------------------------------------------------


@pytest.fixture(scope="module", params=LQR, ids=IDS)
def paper_case_runs(request):
    """Cases 1 and 2 under the default LQR gains: one compile per controller."""
    controller_name, model_name = request.param
    controller, model = setup(controller_name, model_name)
    run = jax.jit(lambda s: jc.simulate(model, controller, s, config=CONFIG, record=True))
    results = {case: run(jc.make_scenario(model, **jc.PAPER_CASES[case])) for case in (1, 2)}
    metrics = {case: jc.sim.metrics_to_python(r.metrics) for case, r in results.items()}
    return controller_name, metrics, results[1].trajectory


@pytest.mark.slow
def test_lqr_balances_case_1(paper_case_runs):
    name, metrics, _ = paper_case_runs
    m = metrics[1]
    assert not m["fell"] and not m["diverged"] and m["balanced"]
    assert abs(m["final_theta_b"]) < 0.02
    assert m["max_abs_theta_b"] < 0.3
    assert m["peak_abs_tau_w"] < 150.0
    assert m["peak_abs_tau_p"] < 50.0
    assert abs(m["final_speed_error"]) < 1.0  # tracking ω_d = 20 rad/s
    if name == "lqr_pm":
        assert 0.0 < m["max_abs_theta_p"] < 0.6
    else:
        assert m["max_abs_theta_p"] == 0.0


@pytest.mark.slow
def test_lqr_balances_case_2(paper_case_runs):
    """+20 kg the controller does not know about (where HSMC and QSMC fall; SPEC)."""
    _, metrics, _ = paper_case_runs
    m = metrics[2]
    assert not m["fell"] and m["balanced"]
    assert m["max_abs_theta_b"] < 0.2


@pytest.mark.slow
def test_simulation_applies_the_prepared_policy(paper_case_runs):
    """The first held torque is u0 − K x̃(0) of `prepare`'s policy (Case 1's x̃(0))."""
    name, _, trajectory = paper_case_runs
    model_name = jc.control.DEFAULT_MODEL[name]
    policy = jitted_prepare(name)(
        jc.TABLE_2, jc.Reference(omega_d=20.0), setup(name, model_name)[0].default_gains
    )
    n_dof = jc.get_model(model_name).n_dof
    x0 = np.zeros(2 * n_dof)
    x0[0], x0[n_dof + 1] = 0.2, -20.0  # θ_b0 = 0.2, speed error −ω_d
    k, p = np.asarray(policy.feedback), np.asarray(policy.cost_matrix)
    np.testing.assert_allclose(trajectory["tau"][0], -k @ x0, rtol=1e-12)
    assert float(trajectory["cost_to_go"][0]) == pytest.approx(x0 @ p @ x0, rel=1e-12)
    assert np.all(np.diff(np.asarray(trajectory["cost_to_go"])[::1000]) < 0)  # decays (1 s)


@pytest.mark.slow
@pytest.mark.parametrize(("controller_name", "model_name"), LQR, ids=IDS)
def test_rollout_gradient_matches_finite_differences(controller_name, model_name):
    """d(short-horizon cost)/d(weights) through prepare, the Riccati solve and the scan."""
    controller, model = setup(controller_name, model_name)
    config = jc.SimConfig(T=0.1)
    scenario = jc.make_scenario(model, **jc.PAPER_CASES[1])
    names = controller.gain_names
    defaults = np.array([float(v) for v in as_dict(controller.default_gains).values()])

    def cost(log_weights):
        gains = controller.make_gains(
            **dict(zip(names, defaults * jnp.exp(log_weights), strict=True))
        )
        result = jc.simulate(model, controller, scenario, gains, config=config, record=True)
        return jnp.mean(result.trajectory["q"][:, 0] ** 2) + 1e-6 * jnp.mean(
            result.trajectory["tau"] ** 2
        )

    zero = np.zeros(len(names))
    # One program gives the gradient and the differences' values (a second, forward-only
    # compile of the same scan would cost as much again).
    run = jax.jit(jax.value_and_grad(cost))
    grad = np.asarray(run(jnp.asarray(zero))[1])

    def f(log_weights):
        return run(jnp.asarray(log_weights))[0]

    h = 1e-5
    fd = np.array([(float(f(h * e)) - float(f(-h * e))) / (2 * h) for e in np.eye(len(names))])
    assert np.all(np.isfinite(grad))
    assert np.max(np.abs(grad)) > 1e-6
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))


# --- registry, gains and files -------------------------------------------------------------


@pytest.mark.parametrize(("controller_name", "model_name"), LQR, ids=IDS)
def test_registry_and_make_gains(controller_name, model_name):
    controller = jc.get_controller(controller_name)
    assert controller.name == controller_name and controller.model == model_name
    assert jc.control.DEFAULT_MODEL[controller_name] == model_name
    assert controller_name in jc.control.CONTROLLERS
    assert controller.options == {"motor_reaction": False}
    assert jc.get_controller(controller_name, motor_reaction=True).options["motor_reaction"]
    n_dof = jc.get_model(model_name).n_dof
    assert len(controller.gain_names) == 2 * n_dof + n_dof - 1  # Q diagonal, then R diagonal
    gains = controller.make_gains(q_theta_b=3.0, r_w=2e-4)
    assert gains.q_theta_b == 3.0 and gains.r_w == 2e-4
    assert gains.q_dtheta_w == controller.default_gains.q_dtheta_w
    q, r = weight_matrices(gains)
    assert q.shape == (2 * n_dof, 2 * n_dof) and r.shape == (n_dof - 1, n_dof - 1)
    assert float(q[0, 0]) == 3.0 and float(r[0, 0]) == 2e-4
    with pytest.raises(ValueError, match="unknown gain"):
        controller.make_gains(c1=1.0)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="q_theta_w"):
            controller.make_gains(q_theta_w=bad)
    with pytest.raises(ValueError, match="written for"):
        jc.closed_loop(jc.get_model("pendulum" if n_dof == 2 else "conventional"), controller)


def test_public_names():
    assert jc.lqr_cm().name == "lqr_cm" and jc.lqr_pm().name == "lqr_pm"
    assert jc.LQRConventionalGains().r_w == jc.get_controller("lqr_cm").default_gains.r_w
    assert isinstance(jc.get_controller("lqr_pm").default_gains, jc.LQRPendulumGains)
    for name in ("lqr_cm", "lqr_pm", "LQRConventionalGains", "LQRPendulumGains"):
        assert name in jc.__all__


@pytest.mark.parametrize(("controller_name", "model_name"), LQR, ids=IDS)
def test_gains_file_round_trip(controller_name, model_name, tmp_path):
    controller = jc.get_controller(controller_name)
    gains = random_weights(controller, np.random.default_rng(4))
    path = tmp_path / "gains.json"
    save_gains(path, controller, gains)
    loaded = load_gains(path, controller)
    assert type(loaded) is type(gains)
    assert as_dict(loaded) == {k: float(v) for k, v in as_dict(gains).items()}
    other = "lqr_pm" if controller_name == "lqr_cm" else "lqr_cm"
    with pytest.raises(ValueError, match="is for controller"):
        load_gains(path, jc.get_controller(other))
