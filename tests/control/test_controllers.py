"""HSMC and QSMC against the reaching laws they are derived from (Section 4).

With the plant equal to the nominal model, the control law makes the sliding surfaces
obey exactly the chosen dynamics: Eq. (16) σ̇_s = −k1 sign(σ_s) − k2 σ_s for HSMC and
Eq. (22) σ̇_i = −ρ_i σ_i / (|σ_i| + ε_i) for QSMC. σ̇ is computed here from the plant's
forward dynamics (Eq. 6: σ̇1 = c1 e2 + θ̈_b, σ̇2 = c2 e4 + θ̈_w), independently of the
controller's internals.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxchair as jc

from ..helpers import random_params, random_states

N = 64


def random_inputs(n_dof, seed):
    rng = np.random.default_rng(seed)
    q, dq = random_states(rng, n_dof, N)
    q[:, 0] = rng.uniform(-1.2, 1.2, size=N)  # pitch within the fall limit
    t = rng.uniform(0.0, 20.0, size=N)
    omega = rng.uniform(-25.0, 25.0, size=N)
    return jnp.asarray(q), jnp.asarray(dq), jnp.asarray(t), jnp.asarray(omega)


def surface_rates(model, controller, gains, nominal, q, dq, t, omega):
    """(σ1, σ2, σ̇1, σ̇2, τ) with the nominal plant, at a batch of states."""

    @jax.jit
    @jax.vmap
    def one(q, dq, t, omega):
        state = jc.ChairState(q=q, dq=dq)
        reference = jc.Reference(omega_d=omega)
        tau, diag = controller.control(state, t, reference, nominal, gains)
        ddq = jc.physics.forward_dynamics(model, state, tau, nominal)
        e2, e4 = dq[0], dq[1] - omega
        return diag["sigma1"], diag["sigma2"], gains.c1 * e2 + ddq[0], gains.c2 * e4 + ddq[1], tau

    return one(q, dq, t, omega)


def test_surfaces_match_eq_5():
    controller = jc.qsmc()
    gains = controller.default_gains
    state = jc.ChairState(q=jnp.array([0.1, 3.0, 0.2]), dq=jnp.array([0.4, 15.0, -1.0]))
    reference = jc.Reference(omega_d=20.0)
    _, diag = controller.control(state, jnp.array(0.5), reference, jc.TABLE_2, gains)
    assert float(diag["sigma1"]) == pytest.approx(1.0 * 0.1 + 0.4)
    assert float(diag["sigma2"]) == pytest.approx(0.4 * (3.0 - 20.0 * 0.5) + (15.0 - 20.0))


@pytest.mark.parametrize("width", [None, 0.1])
def test_hsmc_reaching_law(width):
    model = jc.conventional()
    controller = jc.hsmc() if width is None else jc.hsmc(switching=jc.control.smooth_sign(width))
    gains = jc.HSMCGains(c1=1.5, c2=0.05, alpha=1.0, beta=0.03, k1=1.0, k2=0.36)
    q, dq, t, omega = random_inputs(2, seed=0)
    s1, s2, ds1, ds2, tau = surface_rates(model, controller, gains, jc.TABLE_2, q, dq, t, omega)
    sigma_s = gains.alpha * s1 + gains.beta * s2
    switch = np.sign(sigma_s) if width is None else np.tanh(sigma_s / width)
    expected = -gains.k1 * switch - gains.k2 * sigma_s
    actual = gains.alpha * ds1 + gains.beta * ds2
    scale = np.abs(np.asarray(tau[:, 0])) * 1e-12 + 1e-10
    np.testing.assert_allclose(actual, expected, rtol=0, atol=float(np.max(scale)))
    assert np.ptp(np.asarray(tau)) > 1.0


def test_hsmc_sign_of_zero_is_zero():
    """SPEC: sign(0) = 0, so on σ_s = 0 only the equivalent controls act (σ̇_s = 0)."""
    model, controller = jc.conventional(), jc.hsmc()
    gains = controller.default_gains
    # θ_b = e1 = 0, θ̇_b = 0 and θ̇_w = ω_d at θ_w = θ_wd: all errors zero, σ_s = 0.
    q, dq = jnp.array([[0.0, 5.0]]), jnp.array([[0.0, 20.0]])
    t, omega = jnp.array([0.25]), jnp.array([20.0])
    s1, s2, ds1, ds2, _ = surface_rates(model, controller, gains, jc.TABLE_2, q, dq, t, omega)
    assert float(s1[0]) == 0.0 and float(s2[0]) == 0.0
    assert abs(float(gains.alpha * ds1[0] + gains.beta * ds2[0])) < 1e-12


@pytest.mark.parametrize("seed", [0, 1])
def test_qsmc_reaching_law(seed):
    model, controller = jc.pendulum(), jc.qsmc()
    gains = jc.QSMCGains(c1=1.3, c2=0.4, rho1=0.7, rho2=0.2, eps1=0.05, eps2=0.1)
    nominal = jc.TABLE_2 if seed == 0 else random_params(np.random.default_rng(seed))
    q, dq, t, omega = random_inputs(3, seed=seed)
    s1, s2, ds1, ds2, tau = surface_rates(model, controller, gains, nominal, q, dq, t, omega)
    expected_1 = -gains.rho1 * s1 / (np.abs(s1) + gains.eps1)
    expected_2 = -gains.rho2 * s2 / (np.abs(s2) + gains.eps2)
    atol = float(np.max(np.abs(np.asarray(tau)))) * 1e-11 + 1e-10
    np.testing.assert_allclose(ds1, expected_1, rtol=0, atol=atol)
    np.testing.assert_allclose(ds2, expected_2, rtol=0, atol=atol)


@pytest.mark.slow
def test_qsmc_matches_printed_eq_23():
    """The 2×2 solve equals Eq. (23) as printed, wherever M⁻¹23 ≠ 0 (away from singular)."""
    controller = jc.qsmc()
    gains = controller.default_gains
    q, dq, t, omega = random_inputs(3, seed=3)

    @jax.vmap
    def both(q, dq, t, omega):
        state = jc.ChairState(q=q, dq=dq)
        reference = jc.Reference(omega_d=omega)
        tau, diag = controller.control(state, t, reference, jc.TABLE_2, gains)
        mass, h, g = jc.physics.pendulum_terms(q, dq, jc.TABLE_2)
        inv = jnp.linalg.inv(mass)  # LAPACK: independent of the closed forms
        hg = h + g
        s1, s2 = diag["sigma1"], diag["sigma2"]
        f1 = -gains.rho1 * s1 / (jnp.abs(s1) + gains.eps1) - gains.c1 * dq[0] + inv[0] @ hg
        f2 = -gains.rho2 * s2 / (jnp.abs(s2) + gains.eps2) - gains.c2 * (dq[1] - omega)
        f2 = f2 + inv[1] @ hg
        tau_w = (f1 - inv[0, 2] / inv[1, 2] * f2) / (inv[0, 1] - inv[1, 1] * inv[0, 2] / inv[1, 2])
        tau_p = (f1 - inv[0, 1] * tau_w) / inv[0, 2]
        det = inv[0, 1] * inv[1, 2] - inv[0, 2] * inv[1, 1]
        return tau, jnp.stack([tau_w, tau_p]), diag["decoupling_det"], det

    tau, tau_printed, det, det_ref = both(q, dq, t, omega)
    np.testing.assert_allclose(tau, tau_printed, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(det, det_ref, rtol=1e-12)


def test_qsmc_singular_decoupling_gives_zero_torque():
    """J_p = 0 and b = l' make M13 = 0 at θ_p = 0, so det = 0 exactly: flagged, not inf."""
    controller = jc.qsmc()
    nominal = jc.TABLE_2.replace(J_p=0.0, b=0.2)
    state = jc.ChairState(q=jnp.array([0.1, 0.0, 0.0]), dq=jnp.zeros(3))
    tau, diag = controller.control(
        state, jnp.array(0.0), jc.Reference(), nominal, controller.default_gains
    )
    assert float(diag["decoupling_det"]) == 0.0
    np.testing.assert_array_equal(tau, [0.0, 0.0])


def test_smooth_sign():
    f = jc.control.smooth_sign(0.5)
    np.testing.assert_allclose(f(jnp.array([-10.0, 0.0, 0.25])), np.tanh([-20.0, 0.0, 0.5]))
    for width in (0.0, -1.0):
        with pytest.raises(ValueError, match="width"):
            jc.control.smooth_sign(width)
    assert jc.hsmc().options["switching"] == "sign"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("model_name", "controller", "gain"),
    [
        ("conventional", jc.hsmc(switching=jc.control.smooth_sign(0.05)), "k2"),
        ("pendulum", jc.qsmc(), "c1"),
    ],
    ids=["hsmc-smooth", "qsmc"],
)
def test_gradient_through_simulation_matches_finite_difference(model_name, controller, gain):
    """d(final θ_b)/d(gain) by autodiff through the scan vs a central difference."""
    model = jc.get_model(model_name)
    config = jc.SimConfig(T=0.1)
    scenario = jc.make_scenario(model, **jc.PAPER_CASES[1])

    def final_pitch(value):
        gains = controller.make_gains(**{gain: value})  # a tracer: validation skips it
        result = jc.simulate(model, controller, scenario, gains, config=config, record=False)
        return result.metrics.final_theta_b

    value = float(getattr(controller.default_gains, gain))
    # One program gives the gradient and the differences' values (a second, forward-only
    # compile of the same scan would cost as much again).
    run = jax.jit(jax.value_and_grad(final_pitch))
    grad = float(run(jnp.asarray(value))[1])
    h = 1e-5 * value
    fd = (float(run(jnp.asarray(value + h))[0]) - float(run(jnp.asarray(value - h))[0])) / (2 * h)
    assert np.isfinite(grad) and abs(grad) > 1e-6
    assert grad == pytest.approx(fd, rel=1e-5)
