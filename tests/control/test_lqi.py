"""LQI (`lqi_cm`, `lqi_pm`): LQR with the controller's own wheel-speed integrator.

The design is checked against python-control's `lqr` with `integral_action` (a test-only
dependency: skipped where it is missing), which augments the pair itself; the integrator
against the readings it integrates; the defaults on SPEC's cases and a ramp in a sweep.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxchair as jc
from jaxchair._pytree import as_dict
from jaxchair.control.lqi import augment_integrator
from jaxchair.control.lqr import linearize_upright, weight_matrices
from jaxchair.studies.spec import SweepSpec
from jaxchair.studies.sweep import run_sweep

LQI = [("lqi_cm", "conventional"), ("lqi_pm", "pendulum")]
IDS = ["lqi_cm", "lqi_pm"]


@functools.cache
def jitted_linearize(model_name):
    model = jc.get_model(model_name)
    return jax.jit(lambda params, omega_d: linearize_upright(model, params, omega_d))


@functools.cache
def jitted_prepare(controller_name):
    return jax.jit(jc.get_controller(controller_name).prepare)


def test_registry_and_gains():
    for name, model in LQI:
        controller = jc.get_controller(name)
        assert controller.model == model and controller.stateful
        assert "q_theta_w" not in controller.gain_names  # z stands for the wheel angle
    with pytest.raises(ValueError, match="q_z"):
        jc.LQIPendulumGains(q_z=-1.0)


def test_augmented_pair():
    """θ_w's row and column go, ż = θ̇_w − ω_d comes in as a last row with a zero column."""
    rng = np.random.default_rng(0)
    for n, m in ((2, 1), (3, 2)):
        a, b = rng.normal(size=(2 * n, 2 * n)), rng.normal(size=(2 * n, m))
        a_i, b_i = (np.asarray(x) for x in jax.jit(augment_integrator)(a, b))
        keep = [0, *range(2, 2 * n)]
        np.testing.assert_array_equal(a_i[:-1, :-1], a[np.ix_(keep, keep)])
        np.testing.assert_array_equal(b_i[:-1], b[keep])
        np.testing.assert_array_equal(a_i[:, -1], 0)
        np.testing.assert_array_equal(b_i[-1], 0)
        np.testing.assert_array_equal(a_i[-1, :-1], np.eye(2 * n - 1)[keep.index(n + 1)])
    # With the pitch integrator (the pendulum chair's): a second row, ż_b = θ_b.
    a, b = rng.normal(size=(6, 6)), rng.normal(size=(6, 2))
    a_i, b_i = (np.asarray(x) for x in jax.jit(augment_integrator, static_argnums=2)(a, b, True))
    np.testing.assert_array_equal(a_i[:-2, :-2], a[np.ix_([0, 2, 3, 4, 5], [0, 2, 3, 4, 5])])
    np.testing.assert_array_equal(a_i[-2:, :-2], np.eye(5)[[3, 0]])  # θ̇_w, θ_b
    np.testing.assert_array_equal(a_i[:, -2:], 0)
    np.testing.assert_array_equal(b_i[-2:], 0)


@pytest.mark.slow
@pytest.mark.parametrize(("controller_name", "model_name"), LQI, ids=IDS)
@pytest.mark.parametrize("seed", [None, 0, 1])
@pytest.mark.parametrize("omega_d", [20.0, 4.0])
def test_gain_and_poles_match_python_control(controller_name, model_name, seed, omega_d):
    """K and the closed-loop poles eig(A_I − B_I K) against `control.lqr` with
    `integral_action`, on the same linearization with θ_w dropped (in numpy, here)."""
    control = pytest.importorskip("control")
    controller = jc.get_controller(controller_name)
    gains = controller.default_gains
    if seed is not None:
        rng = np.random.default_rng(seed)
        gains = controller.make_gains(
            **{k: float(v) * 10 ** rng.uniform(-1, 1) for k, v in as_dict(gains).items()}
        )
    gains = jax.tree_util.tree_map(jnp.float64, gains)
    reference = jc.Reference(omega_d=jnp.float64(omega_d))
    policy = jitted_prepare(controller_name)(jc.TABLE_2, reference, gains)
    a, b, _, _ = (np.asarray(x) for x in jitted_linearize(model_name)(jc.TABLE_2, omega_d))
    n = a.shape[0] // 2
    keep = [0, *range(2, 2 * n)]
    a_r, b_r = a[np.ix_(keep, keep)], b[keep]
    # The integrated outputs: the wheel-speed error, and on the pendulum chair the pitch.
    rows = [keep.index(n + 1)] + ([0] if model_name == "pendulum" else [])
    speed = np.eye(2 * n - 1)[rows]
    m = len(rows)
    q, r = (np.asarray(x) for x in weight_matrices(gains))
    sys = control.ss(a_r, b_r, np.eye(2 * n - 1), 0)
    k_ref, _, poles_ref = control.lqr(sys, q, r, integral_action=speed)
    k = np.asarray(policy.feedback)
    np.testing.assert_allclose(k, k_ref, rtol=1e-7, atol=1e-9 * np.max(np.abs(k_ref)))
    a_i = np.block([[a_r, np.zeros((2 * n - 1, m))], [speed, np.zeros((m, m))]])
    b_i = np.vstack([b_r, np.zeros((m, b.shape[1]))])
    poles = np.linalg.eigvals(a_i - b_i @ k)
    assert np.all(poles.real < 0)
    np.testing.assert_allclose(
        np.sort_complex(poles), np.sort_complex(poles_ref), rtol=1e-6, atol=1e-9
    )


@pytest.mark.slow
@pytest.mark.parametrize(("controller_name", "model_name"), LQI[:1], ids=IDS[:1])
def test_with_lqr_weights_it_is_lqr_with_z_for_the_wheel_angle(controller_name, model_name):
    """In the linear model z and e3 = θ_w − ω_d t obey the same equation (both start at 0),
    so LQI with LQR's weights (q_z = q_theta_w) has LQR's gain, its columns reordered. (The
    pendulum chair's LQI also integrates the pitch, which LQR has no counterpart of.)"""
    lqr = jc.get_controller(controller_name.replace("lqi", "lqr"))
    weights = as_dict(lqr.default_gains)
    weights["q_z"] = weights.pop("q_theta_w")
    gains = jc.get_controller(controller_name).make_gains(**weights)
    reference = jc.Reference(omega_d=jnp.float64(20.0))
    k_lqi = np.asarray(jitted_prepare(controller_name)(jc.TABLE_2, reference, gains).feedback)
    k_lqr = np.asarray(jitted_prepare(lqr.name)(jc.TABLE_2, reference, lqr.default_gains).feedback)
    order = [0, 2, 3, 1] if model_name == "conventional" else [0, 2, 3, 4, 5, 1]
    np.testing.assert_allclose(k_lqi, k_lqr[:, order], rtol=1e-9, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize(("controller_name", "model_name"), LQI, ids=IDS)
def test_the_integral_is_of_the_readings_at_control_instants(controller_name, model_name):
    """With a control period of 3 steps, z at each control instant is the sum of
    (its reading's θ̇_w − ω_d) × 3 dt over the instants so far; between them it is held."""
    model, controller = jc.get_model(model_name), jc.get_controller(controller_name)
    dt, every = 1e-3, 3
    config = jc.SimConfig(T=0.3, dt=dt, control_every=every)
    scenario = jc.make_scenario(model, 0.1, 10.0, 10.0, dtype=jnp.float64)
    trajectory = jax.jit(lambda s: jc.simulate(model, controller, s, config=config))(
        scenario
    ).trajectory
    z = np.asarray(trajectory["speed_integral"])
    k = np.arange(config.n_steps)
    instants = k[k % every == 0]
    error = np.asarray(trajectory["dq"])[instants, 1] - 10.0
    expected = np.cumsum(np.r_[0.0, np.full(len(instants) - 1, every * dt)] * error)
    np.testing.assert_allclose(z[instants], expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(z, np.repeat(z[instants], every))
    assert np.abs(expected[-1]) > 1e-3  # the chair really was off speed


RAMP = 0.083  # rad, about 1:12


@pytest.mark.slow
def test_sweep_balances_and_tracks_the_paper_cases_and_a_ramp():
    """Both chairs with the default weights, in a sweep (float64, dt 1 ms, T 20 s): SPEC's
    Case 1 and Case 2, and 1:12 uphill with a rider 20 kg heavier than believed at
    ω_d = 4 rad/s, each balanced and at speed within SPEC's limits (150 / 50 N·m)."""
    spec = SweepSpec(
        controllers=("lqi_cm", "lqi_pm"),
        points={
            "theta_b0": (0.2, 0.1, 0.0),
            "omega_d": (20.0, 10.0, 4.0),
            "delta_m_b": (0.0, 20.0, 20.0),
            "slope": (0.0, 0.0, RAMP),
        },
    )
    result = run_sweep(spec, progress=False)
    assert bool(result["tracking"].all()), result["tracking"].values
    assert float(result["peak_abs_tau_w"].max()) <= 150.0
    assert float(result["peak_abs_tau_p"].max()) <= 50.0
