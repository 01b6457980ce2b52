"""`jaxchair.simulate`: batching, dtypes, recording, zero-order hold, falls, divergence."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxchair as jc

from ..helpers import PAIRS, assert_metrics_close, metrics_dict

DT = 1e-3
SHORT = jc.SimConfig(T=0.5)


def setup(model_name, controller_name):
    return jc.get_model(model_name), jc.get_controller(controller_name)


@functools.cache
def _runner(model_name, controller_name, config, record):
    model, controller = setup(model_name, controller_name)
    return jax.jit(lambda s, g: jc.simulate(model, controller, s, g, config=config, record=record))


def runner(model, controller, config, record):
    """One jitted run, (scenario, gains) -> SimResult, compiled once per configuration."""
    return _runner(model.name, controller.name, config, record)


def stack(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


def take(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def with_initial(scenario, q=None, dq=None):
    initial = jc.ChairState(
        q=scenario.initial.q if q is None else jnp.asarray(q, scenario.initial.q.dtype),
        dq=scenario.initial.dq if dq is None else jnp.asarray(dq, scenario.initial.dq.dtype),
    )
    return jc.Scenario(
        initial=initial,
        plant=scenario.plant,
        nominal=scenario.nominal,
        reference=scenario.reference,
    )


# --- batching, dtypes, recording ---------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name"), PAIRS)
def test_vmap_matches_separate_runs(model_name, controller_name):
    """A batch over θ_b0 (and the plant's Δm_b) equals the same runs made one by one."""
    model, controller = setup(model_name, controller_name)
    config = jc.SimConfig(T=1.0)
    theta_b0 = jnp.array([0.05, 0.2, 0.35])
    delta_m_b = jnp.array([0.0, -10.0, 15.0])

    def run(theta, dm):
        scenario = jc.make_scenario(model, theta_b0=theta, omega_d=20.0, delta_m_b=dm)
        return jc.simulate(model, controller, scenario, config=config, record=False).metrics

    batched = jax.jit(jax.vmap(run))(theta_b0, delta_m_b)
    single = jax.jit(run)
    assert np.asarray(batched.max_abs_theta_b).shape == (3,)
    for i in range(3):
        assert_metrics_close(
            take(batched, i), single(theta_b0[i], delta_m_b[i]), rtol=1e-10, atol=1e-12
        )
    # The three runs differ, so equality is not trivially satisfied.
    assert len(set(np.asarray(batched.peak_abs_tau_w).round(6))) == 3


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name"), PAIRS)
def test_float32_and_float64(model_name, controller_name):
    model, controller = setup(model_name, controller_name)
    config = jc.SimConfig(T=2.0)
    run = runner(model, controller, config, record=True)
    results = {}
    for dtype in (jnp.float32, jnp.float64):
        scenario = jc.make_scenario(model, **jc.PAPER_CASES[1], dtype=dtype)
        result = run(scenario, None)
        for leaf in jax.tree_util.tree_leaves((result.final_state, result.trajectory)):
            if leaf.dtype != jnp.bool_ and leaf.dtype != jnp.int32:
                assert leaf.dtype == dtype
        for name, value in metrics_dict(result.metrics).items():
            assert value.dtype in (np.bool_, np.dtype(dtype)), name
        results[dtype] = result
    m32, m64 = (
        metrics_dict(results[jnp.float32].metrics),
        metrics_dict(results[jnp.float64].metrics),
    )
    for name in ("fell", "balanced", "pendulum_overrun"):
        assert m32[name] == m64[name]
    for name in ("max_abs_theta_b", "peak_abs_tau_w", "peak_abs_power_w", "energy_w"):
        np.testing.assert_allclose(m32[name], m64[name], rtol=1e-3, err_msg=name)
    np.testing.assert_allclose(m32["final_dtheta_w"], m64["final_dtheta_w"], rtol=1e-4)
    q32 = np.asarray(results[jnp.float32].trajectory["q"], dtype=np.float64)
    q64 = np.asarray(results[jnp.float64].trajectory["q"])
    np.testing.assert_allclose(q32, q64, rtol=0, atol=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name"), PAIRS)
def test_record_false_equals_record_true(model_name, controller_name):
    model, controller = setup(model_name, controller_name)
    scenario = jc.make_scenario(model, **jc.PAPER_CASES[1])
    recorded = runner(model, controller, SHORT, record=True)(scenario, None)
    bare = runner(model, controller, SHORT, record=False)(scenario, None)
    assert bare.trajectory is None
    assert_metrics_close(bare.metrics, recorded.metrics, rtol=1e-13)
    np.testing.assert_allclose(bare.final_state.q, recorded.final_state.q, rtol=1e-13)
    np.testing.assert_allclose(bare.final_state.dq, recorded.final_state.dq, rtol=1e-13)
    n = SHORT.n_steps
    traj = recorded.trajectory
    assert traj["q"].shape == traj["dq"].shape == (n, model.n_dof)
    assert traj["tau"].shape == traj["power"].shape == (n, model.n_inputs)
    assert traj["t"].shape == traj["alive"].shape == (n,)
    for name in controller.diagnostic_names:
        assert traj[name].shape == (n,)


# --- the zero-order hold -----------------------------------------------------------------


def controller_at(controller, scenario, q, dq, t):
    """The controller evaluated directly at recorded states (an independent call)."""

    def one(q, dq, t):
        state = jc.ChairState(q=q, dq=dq)
        return controller.control(
            state, t, scenario.reference, scenario.nominal, controller.default_gains
        )[0]

    return np.asarray(jax.jit(jax.vmap(one))(q, dq, t))


def next_states(model, scenario, q, dq, tau):
    """One plant RK4 step from each recorded state with its recorded torque."""

    def one(q, dq, tau):
        s = jc.sim.plant_step(model, jc.ChairState(q=q, dq=dq), tau, scenario.plant, DT)
        return s.q, s.dq

    return jax.jit(jax.vmap(one))(q, dq, tau)


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name"), PAIRS)
def test_zero_order_hold_every_step(model_name, controller_name):
    model, controller = setup(model_name, controller_name)
    scenario = jc.make_scenario(model, **jc.PAPER_CASES[1])
    # control_every = 1 is the default: the same (hashable, static) configuration.
    assert jc.SimConfig(T=0.5, control_every=1) == SHORT
    assert hash(jc.SimConfig(T=0.5, control_every=1)) == hash(SHORT)
    result = runner(model, controller, SHORT, record=True)(scenario, None)
    traj = result.trajectory

    # tau[k] is the controller's output at the sample (x_k, t_k) ...
    tau_ref = controller_at(controller, scenario, traj["q"], traj["dq"], traj["t"])
    np.testing.assert_allclose(traj["tau"], tau_ref, rtol=1e-12, atol=1e-12)
    # ... held over the step: x_{k+1} is one RK4 step from x_k with tau[k].
    q_next, dq_next = next_states(model, scenario, traj["q"], traj["dq"], traj["tau"])
    np.testing.assert_allclose(q_next[:-1], traj["q"][1:], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(dq_next[:-1], traj["dq"][1:], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(q_next[-1], result.final_state.q, rtol=1e-12, atol=1e-14)

    # power = τ θ̇ of the wheel (and the pendulum) at the sample instant.
    tau, dq = np.asarray(traj["tau"]), np.asarray(traj["dq"])
    np.testing.assert_array_equal(traj["power"], tau * dq[:, 1 : 1 + model.n_inputs])
    np.testing.assert_array_equal(traj["power"][:, 0], tau[:, 0] * dq[:, 1])
    if model.n_inputs == 2:
        np.testing.assert_array_equal(traj["power"][:, 1], tau[:, 1] * dq[:, 2])


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name"), PAIRS)
def test_control_every_holds_torques(model_name, controller_name):
    every = 5
    model, controller = setup(model_name, controller_name)
    scenario = jc.make_scenario(model, **jc.PAPER_CASES[1])
    config = jc.SimConfig(T=0.5, control_every=every)
    traj = runner(model, controller, config, record=True)(scenario, None).trajectory
    tau = np.asarray(traj["tau"])
    blocks = tau.reshape(-1, every, model.n_inputs)
    # Constant within each block of 5 steps, and changing from block to block.
    np.testing.assert_array_equal(blocks, np.broadcast_to(blocks[:, :1], blocks.shape))
    assert np.all(np.abs(np.diff(blocks[:, 0, 0])) > 0)
    for name in controller.diagnostic_names:
        diag = np.asarray(traj[name]).reshape(-1, every)
        np.testing.assert_array_equal(diag, np.broadcast_to(diag[:, :1], diag.shape))
    # The block's torque is the controller at the block's first sample.
    starts = slice(None, None, every)
    tau_ref = controller_at(
        controller, scenario, traj["q"][starts], traj["dq"][starts], traj["t"][starts]
    )
    np.testing.assert_allclose(blocks[:, 0], tau_ref, rtol=1e-12, atol=1e-12)
    # And the plant integrates with the held torque at every step in between.
    q_next, _ = next_states(model, scenario, traj["q"], traj["dq"], traj["tau"])
    np.testing.assert_allclose(q_next[:-1], traj["q"][1:], rtol=1e-12, atol=1e-14)
    # It is a different closed loop from control_every = 1.
    tau_1 = runner(model, controller, SHORT, record=True)(scenario, None).trajectory["tau"]
    assert np.max(np.abs(np.asarray(tau_1) - tau)) > 1e-3


@pytest.mark.slow
def test_closed_loop_init_step_matches_simulate():
    model, controller = setup("pendulum", "qsmc")
    scenario = jc.make_scenario(model, **jc.PAPER_CASES[1])
    gains = controller.default_gains
    sim = jc.closed_loop(model, controller, SHORT)
    carry = sim.init(scenario, gains)
    step = jax.jit(sim.step)
    records = []
    for _ in range(10):
        carry, rec = step(carry, scenario, gains)
        records.append(rec)
    assert int(carry.step) == 10
    traj = runner(model, controller, SHORT, record=True)(scenario, None).trajectory
    for key in ("q", "dq", "tau", "power", "sigma1", "decoupling_det"):
        np.testing.assert_allclose(
            np.stack([r[key] for r in records]), traj[key][:10], rtol=1e-13, err_msg=key
        )
    np.testing.assert_allclose(carry.state.q, traj["q"][10], rtol=1e-13)


def test_pairing_is_checked():
    scenario = jc.make_scenario(jc.pendulum())
    with pytest.raises(ValueError, match="qsmc"):
        jc.simulate(jc.conventional(), jc.qsmc(), scenario, config=SHORT)
    with pytest.raises(ValueError, match="hsmc"):
        jc.closed_loop(jc.pendulum(), jc.hsmc())


# --- falls -------------------------------------------------------------------------------

# Scenarios that fall within a short horizon: CM with a huge mass error, PM Case 2.
FALLS = [
    ("conventional", "hsmc", dict(theta_b0=1.0, omega_d=10.0, delta_m_b=100.0), 0.5),
    ("pendulum", "qsmc", dict(jc.PAPER_CASES[2]), 1.5),
]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("model_name", "controller_name", "case", "horizon"), FALLS, ids=["hsmc", "qsmc"]
)
def test_fall_metrics_only_before_fall(model_name, controller_name, case, horizon):
    model, controller = setup(model_name, controller_name)
    scenario = jc.make_scenario(model, **case)
    config = jc.SimConfig(T=horizon)
    result = runner(model, controller, config, record=True)(scenario, None)
    m = jc.sim.metrics_to_python(result.metrics)
    traj = jax.tree_util.tree_map(np.asarray, result.trajectory)
    alive = traj["alive"]

    assert m["fell"] and not m["diverged"] and not m["balanced"]
    k = int(np.argmin(alive))  # first sample after the fall
    assert 0 < k < len(alive)
    assert np.all(alive[:k]) and not np.any(alive[k:])
    assert m["t_fall"] == pytest.approx(k * DT, abs=1e-9)
    q, dq, tau, power = traj["q"], traj["dq"], traj["tau"], traj["power"]
    assert abs(q[k, 0]) >= np.pi / 2 > abs(q[k - 1, 0])

    # Frozen where it fell: every later sample and the final state are the fall state.
    np.testing.assert_array_equal(q[k:], np.broadcast_to(q[k], q[k:].shape))
    np.testing.assert_array_equal(np.asarray(result.final_state.q), q[k])
    assert m["final_theta_b"] == q[k, 0] and m["final_dtheta_w"] == dq[k, 1]
    assert m["final_speed_error"] == pytest.approx(dq[k, 1] - case["omega_d"], rel=1e-14)

    # Peaks and energies only over the samples before the fall.
    rtol = 1e-12
    assert m["peak_abs_tau_w"] == pytest.approx(np.max(np.abs(tau[alive, 0])), rel=rtol)
    assert m["peak_abs_power_w"] == pytest.approx(np.max(np.abs(power[alive, 0])), rel=rtol)
    assert m["energy_w"] == pytest.approx(np.sum(np.abs(power[alive, 0])) * DT, rel=rtol)
    speed_error = dq[alive, 1] - case["omega_d"]
    assert m["rms_speed_error"] == pytest.approx(np.sqrt(np.mean(speed_error**2)), rel=rtol)
    # max|θ| over the states visited up to and including the fall.
    assert m["max_abs_theta_b"] == np.max(np.abs(q[: k + 1, 0]))
    if model.n_inputs == 2:
        assert m["peak_abs_tau_p"] == pytest.approx(np.max(np.abs(tau[alive, 1])), rel=rtol)
        assert m["energy_p"] == pytest.approx(np.sum(np.abs(power[alive, 1])) * DT, rel=rtol)
        assert m["max_abs_theta_p"] == np.max(np.abs(q[: k + 1, 2]))
        det = np.abs(traj["decoupling_det"][alive])
        assert m["min_abs_det"] == pytest.approx(np.min(det), rel=rtol)
    else:
        assert np.isnan(m["min_abs_det"])
    # The masking matters: the controller keeps acting on the frozen state after the fall.
    assert np.sum(np.abs(power[:, 0])) * DT > m["energy_w"] * (1 + 1e-6)


# --- divergence --------------------------------------------------------------------------

ABSURD = [
    ("pendulum", "qsmc", {"rho1": 1e12}, False),
    ("conventional", "hsmc", {"k2": 1e15}, False),
    ("pendulum", "qsmc", {"rho1": 1e200}, True),
    ("conventional", "hsmc", {"k2": 1e300}, True),
]


def assert_finite_metrics(m, controller_name):
    """All metrics finite, except SPEC's NaN semantics (t_fall, min_abs_det)."""
    for name, value in m.items():
        if name == "t_fall":
            assert np.isnan(value) != m["fell"], name
        elif name == "min_abs_det":
            assert np.isnan(value) == (controller_name == "hsmc"), name
        else:
            assert np.isfinite(value), f"{name} = {value}"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("model_name", "controller_name", "gains", "diverges"),
    ABSURD,
    ids=["qsmc-rho1=1e12", "hsmc-k2=1e15", "qsmc-rho1=1e200", "hsmc-k2=1e300"],
)
def test_absurd_gains_fall_with_finite_metrics(model_name, controller_name, gains, diverges):
    model, controller = setup(model_name, controller_name)
    scenario = jc.make_scenario(model, **jc.PAPER_CASES[1])
    config = jc.SimConfig(T=0.1)
    normal = controller.default_gains
    absurd = controller.make_gains(**gains)
    run = runner(model, controller, config, record=False)
    m = jc.sim.metrics_to_python(run(scenario, absurd).metrics)
    assert m["fell"] and not m["balanced"]
    assert m["diverged"] is diverges
    assert np.isfinite(m["t_fall"]) and m["t_fall"] <= config.T
    assert_finite_metrics(m, controller_name)
    result = run(scenario, absurd)
    assert np.all(np.isfinite(np.asarray(result.final_state.q)))

    # Vmapped together with normal runs, the normal ones are unchanged.
    other = jc.make_scenario(model, theta_b0=0.1, omega_d=10.0)
    scenarios = stack([scenario, scenario, other])
    batched_gains = stack([normal, absurd, normal])
    batched = jax.jit(jax.vmap(run))(scenarios, batched_gains).metrics
    for i, (s, g) in ((0, (scenario, normal)), (2, (other, normal))):
        assert_metrics_close(take(batched, i), run(s, g).metrics, rtol=1e-10, atol=1e-12)
    # The absurd run itself: the same verdicts. (Its numbers agree only to ~1e-9: a batch of 3
    # compiles to other vector code than a single run, and the last-bit difference is
    # amplified by the absurd gain.)
    single = run(scenario, absurd).metrics
    for name in ("fell", "diverged", "balanced", "t_fall"):
        np.testing.assert_array_equal(
            getattr(take(batched, 1), name), getattr(single, name), err_msg=name
        )
    assert not bool(batched.fell[0]) and not bool(batched.fell[2])


# Initial states whose very first controller output is non-finite (H overflows).
NONFINITE = [
    ("conventional", "hsmc", [1e200, 0.0]),
    ("pendulum", "qsmc", [1e200, 0.0, 0.0]),
]


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name", "dq0"), NONFINITE, ids=["hsmc", "qsmc"])
def test_nonfinite_state_is_diverged_and_isolated(model_name, controller_name, dq0):
    model, controller = setup(model_name, controller_name)
    config = jc.SimConfig(T=0.1)
    run = runner(model, controller, config, record=False)
    normal = jc.make_scenario(model, **jc.PAPER_CASES[1])
    bad = with_initial(normal, dq=dq0)
    m = jc.sim.metrics_to_python(run(bad, None).metrics)
    assert m["fell"] and m["diverged"] and not m["balanced"]
    assert m["t_fall"] == pytest.approx(DT)
    # Frozen at its last finite state (the initial one).
    result = run(bad, None)
    np.testing.assert_array_equal(result.final_state.dq, bad.initial.dq)
    # Under vmap the normal scenarios are untouched by the NaNs of the bad one.
    other = jc.make_scenario(model, theta_b0=0.1, omega_d=10.0)
    batched = jax.jit(jax.vmap(lambda s: run(s, None)))(stack([normal, bad, other])).metrics
    assert_metrics_close(take(batched, 0), run(normal, None).metrics, rtol=1e-10, atol=1e-12)
    assert_metrics_close(take(batched, 2), run(other, None).metrics, rtol=1e-10, atol=1e-12)
    assert bool(batched.diverged[1]) and not bool(batched.fell[0])


@pytest.mark.slow
@pytest.mark.parametrize(
    ("model_name", "controller_name", "dq0", "gains"),
    [
        *[(m, c, dq0, {}) for m, c, dq0 in NONFINITE],
        # Finite but absurd gains whose torque overflows to ±inf at the first sample.
        ("pendulum", "qsmc", None, {"rho1": 1e308}),
    ],
    ids=["hsmc-dq0=1e200", "qsmc-dq0=1e200", "qsmc-rho1=1e308"],
)
def test_diverged_metrics_are_finite(model_name, controller_name, dq0, gains):
    model, controller = setup(model_name, controller_name)
    run = runner(model, controller, jc.SimConfig(T=0.1), record=False)
    bad = with_initial(jc.make_scenario(model, **jc.PAPER_CASES[1]), dq=dq0)
    m = jc.sim.metrics_to_python(run(bad, controller.make_gains(**gains)).metrics)
    assert m["diverged"]
    assert_finite_metrics(m, controller_name)
