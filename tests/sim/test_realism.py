"""Beyond the paper: actuator limits and lag, noise, control period and delay, friction.

Every option is off by default; "off" values must give the paper's loop bit for bit, and
each option, switched on, must do exactly what it says, checked against an independent
computation from the recorded trajectory (the controller or the plant called directly).
"""

from __future__ import annotations

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jaxchair as jc
from jaxchair.cli import main
from jaxchair.sim._paths import measure
from jaxchair.studies.runner import run_scenario

from ..helpers import PAIRS, metrics_dict

# The tests that compile a closed loop or a study are `slow`; the validation, codec and
# refusal tests run in the quick loop (`-m "not slow"`).

DT = 1e-3
SHORT = jc.SimConfig(T=0.3)
# Limits that bite at some of Case 1's first 0.3 s (|τ_w| 47 to 67 N·m CM, 56 to 64 N·m PM;
# |τ_p| 0.06 to 1.3 N·m), not at all.
LIMITS = {"conventional": (50.0, np.inf), "pendulum": (60.0, 0.7)}


@functools.cache
def _runner(model_name, controller_name, config, record=True):
    model, controller = jc.get_model(model_name), jc.get_controller(controller_name)
    return jax.jit(lambda s: jc.simulate(model, controller, s, config=config, record=record))


def run(model_name, controller_name, config=SHORT, record=True, **options):
    """(SimResult, trajectory as NumPy) of Case 1 with the given realism options."""
    model = jc.get_model(model_name)
    scenario = jc.make_scenario(model, **jc.PAPER_CASES[1], **options)
    result = _runner(model_name, controller_name, config, record)(scenario)
    traj = None if result.trajectory is None else jax.tree.map(np.asarray, result.trajectory)
    return result, traj


@functools.cache
def _control_fn(controller_name):
    controller = jc.get_controller(controller_name)
    scenario = jc.make_scenario(jc.get_model(controller.model), **jc.PAPER_CASES[1])

    def one(q, dq, t):
        state = jc.ChairState(q=q, dq=dq)
        return controller.control(
            state, t, scenario.reference, scenario.nominal, controller.default_gains
        )[0]

    return jax.jit(jax.vmap(one))


def control_at(controller_name, q, dq, t):
    """The controller called directly on (q, q̇, t) rows, Case 1's reference, paper gains."""
    return np.asarray(_control_fn(controller_name)(q, dq, t))


@functools.cache
def _plant_fn(model_name):
    model = jc.get_model(model_name)

    def one(q, dq, tau):
        s = jc.sim.plant_step(model, jc.ChairState(q=q, dq=dq), tau, jc.TABLE_2, DT)
        return s.q, s.dq

    return jax.jit(jax.vmap(one))


def plant_steps(model_name, q, dq, torques):
    """One plant RK4 step from each row; `torques` an array of rows or a (start, mid, end)
    tuple of arrays of rows."""
    return _plant_fn(model_name)(q, dq, torques)


def assert_same_run(a, b):
    """Bit for bit: every metric, the final state and every trajectory array `a` has."""
    for name, value in metrics_dict(a[0].metrics).items():
        np.testing.assert_array_equal(value, metrics_dict(b[0].metrics)[name], err_msg=name)
    np.testing.assert_array_equal(a[0].final_state.q, b[0].final_state.q)
    for key, value in a[1].items():
        np.testing.assert_array_equal(value, b[1][key], err_msg=key)


# --- off means off -----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name"), PAIRS)
def test_off_values_reproduce_the_paper_bit_for_bit(model_name, controller_name):
    """Infinite limits, zero lag, zero noise, delay 0 and period dt: the paper's run."""
    paper = run(model_name, controller_name)
    assert jc.SimConfig(T=0.3, control_every=1, delay_periods=0) == SHORT
    off = {
        "actuators": jc.Actuators(tau_w_max=np.inf, tau_p_max=np.inf, lag=0.0),
        "sensing": jc.Sensing(key=7),  # every std 0
    }
    for options in ({"sensing": off["sensing"]}, off):  # zero noise alone, and all off
        engaged = run(model_name, controller_name, **options)
        assert_same_run(paper, engaged)
        assert float(engaged[0].metrics.saturated_fraction) == 0.0
    both = run(model_name, controller_name, **off)[1]
    np.testing.assert_array_equal(both["tau_cmd"], both["tau"])
    np.testing.assert_array_equal(both["q_meas"], both["q"])
    # And the paper's run is the paper's loop: τ_k from the controller at (x_k, t_k).
    traj = paper[1]
    expected = control_at(controller_name, traj["q"], traj["dq"], traj["t"])
    np.testing.assert_allclose(traj["tau"], expected, rtol=1e-12, atol=1e-12)


# --- actuators ---------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name"), PAIRS)
@pytest.mark.parametrize("lag", [0.0, 0.02])
def test_saturation_never_exceeded(model_name, controller_name, lag):
    tau_w_max, tau_p_max = LIMITS[model_name]
    actuators = jc.Actuators(tau_w_max=tau_w_max, tau_p_max=tau_p_max, lag=lag)
    result, traj = run(model_name, controller_name, actuators=actuators)
    limits = np.array([tau_w_max, tau_p_max])[: traj["tau"].shape[1]]
    tau, cmd, alive = traj["tau"], traj["tau_cmd"], traj["alive"]
    assert np.all(np.abs(tau) <= limits), "an applied torque left its limit"
    exceeded = np.any(np.abs(cmd) > limits, axis=1)
    assert exceeded.any()  # the limits bite (without lag: at some instants, not all)
    assert lag > 0 or not exceeded.all()
    m = jc.sim.metrics_to_python(result.metrics)
    assert m["saturated_fraction"] == pytest.approx(exceeded[alive].mean(), rel=1e-12)
    assert 0 < m["saturated_fraction"] <= 1
    # peak_abs_tau_* report the applied torque, at most the limit.
    assert m["peak_abs_tau_w"] == pytest.approx(np.max(np.abs(tau[alive, 0])), rel=1e-12)
    assert m["peak_abs_tau_w"] <= tau_w_max
    np.testing.assert_array_equal(traj["power"], tau * traj["dq"][:, 1 : 1 + limits.size])
    if lag == 0.0:  # no lag: the applied torque is the clipped command, held over the step
        np.testing.assert_array_equal(tau, np.clip(cmd, -limits, limits))
        q_next, _ = plant_steps(model_name, traj["q"], traj["dq"], traj["tau"])
        np.testing.assert_allclose(q_next[:-1], traj["q"][1:], rtol=1e-12, atol=1e-14)


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name"), PAIRS)
def test_motor_lag_is_a_first_order_response(model_name, controller_name):
    lag = 0.02
    result, traj = run(model_name, controller_name, actuators=jc.Actuators(lag=lag))
    tau, cmd = traj["tau"], traj["tau_cmd"]
    assert np.all(tau[0] == 0)  # the motor starts at rest
    decay = np.exp(-DT / lag)
    np.testing.assert_allclose(tau[1:], cmd[:-1] + (tau[:-1] - cmd[:-1]) * decay, rtol=1e-12)
    # Within a step the plant sees τ(s) = cmd + (τ_k − cmd) e^(−s/T_m) at RK4's stages.
    mid = cmd + (tau - cmd) * np.exp(-DT / 2 / lag)
    end = cmd + (tau - cmd) * decay
    q_next, dq_next = plant_steps(model_name, traj["q"], traj["dq"], (tau, mid, end))
    np.testing.assert_allclose(q_next[:-1], traj["q"][1:], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(dq_next[:-1], traj["dq"][1:], rtol=1e-12, atol=1e-12)
    held, _ = plant_steps(model_name, traj["q"], traj["dq"], tau)  # a held τ is not it
    assert np.max(np.abs(held[:-1] - traj["q"][1:])) > 1e-12
    # The lag changes the run; the metrics are of the applied torque.
    paper = run(model_name, controller_name)[0]
    assert float(result.metrics.energy_w) != float(paper.metrics.energy_w)
    m = jc.sim.metrics_to_python(result.metrics)
    assert m["energy_w"] == pytest.approx(np.sum(np.abs(traj["power"][:, 0])) * DT, rel=1e-12)
    assert m["saturated_fraction"] == 0.0


# --- sensing -----------------------------------------------------------------------------

NOISE = {"noise_theta_b": 0.01, "noise_dtheta_b": 0.05, "noise_dtheta_w": 0.2}


@pytest.mark.slow
@pytest.mark.parametrize(("model_name", "controller_name"), PAIRS)
def test_noise_is_seeded_and_reaches_the_controller_only(model_name, controller_name):
    noisy = run(model_name, controller_name, sensing=jc.Sensing(**NOISE, key=1))
    again = run(model_name, controller_name, sensing=jc.Sensing(**NOISE, key=1))
    other = run(model_name, controller_name, sensing=jc.Sensing(**NOISE, key=2))
    assert_same_run(noisy, again)
    assert not np.array_equal(noisy[1]["q_meas"], other[1]["q_meas"])
    assert float(noisy[0].metrics.energy_w) != float(other[0].metrics.energy_w)
    traj = noisy[1]
    error_q, error_dq = traj["q_meas"] - traj["q"], traj["dq_meas"] - traj["dq"]
    # The requested stds on the states named, exactly zero on the others.
    for values, index, name in ((error_q, 0, "theta_b"), (error_dq, 0, "dtheta_b")):
        std = values[:, index].std() / NOISE[f"noise_{name}"]
        assert 0.85 < std < 1.15, name
    assert np.all(error_q[:, 1] == 0) and np.all(error_dq[:, 2:] == 0)
    # A fresh draw per control instant: consecutive errors are uncorrelated.
    e = error_q[:, 0]
    assert abs(np.corrcoef(e[1:], e[:-1])[0, 1]) < 0.2
    # The controller acts on the measurement ...
    expected = control_at(controller_name, traj["q_meas"], traj["dq_meas"], traj["t"])
    np.testing.assert_allclose(traj["tau"], expected, rtol=1e-12, atol=1e-12)
    # ... the plant moves from its true state, and the metrics are of the true state.
    q_next, _ = plant_steps(model_name, traj["q"], traj["dq"], traj["tau"])
    np.testing.assert_allclose(q_next[:-1], traj["q"][1:], rtol=1e-12, atol=1e-14)
    m = jc.sim.metrics_to_python(noisy[0].metrics)
    true_max = max(np.max(np.abs(traj["q"][:, 0])), abs(float(noisy[0].final_state.q[0])))
    assert m["max_abs_theta_b"] == true_max


@pytest.mark.slow
def test_noise_is_independent_per_scenario_under_vmap():
    model, controller = jc.pendulum(), jc.qsmc()

    def one(index):
        sensing = jc.Sensing(**NOISE, key=jc.sim.sensing_key(5, index))
        scenario = jc.make_scenario(model, **jc.PAPER_CASES[1], sensing=sensing)
        return jc.simulate(model, controller, scenario, config=SHORT).trajectory["q_meas"]

    batch = np.asarray(jax.jit(jax.vmap(one))(jnp.arange(3)))
    assert not np.array_equal(batch[0], batch[1]) and not np.array_equal(batch[1], batch[2])
    np.testing.assert_allclose(batch[1], np.asarray(jax.jit(one)(1)), rtol=1e-12, atol=1e-14)


# --- control period and delay ---------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    ("model_name", "controller_name", "every", "delay"),
    [("conventional", "hsmc", 1, 1), ("pendulum", "qsmc", 3, 2)],
)
def test_delay_shifts_the_controllers_view(model_name, controller_name, every, delay):
    config = jc.SimConfig(T=0.3, control_every=every, delay_periods=delay)
    sensing = jc.Sensing(noise_theta_b=0.01, key=3)
    result, traj = run(model_name, controller_name, config, sensing=sensing)
    n = config.n_steps
    k = np.arange(n)
    instant = k - k % every  # the control instant whose command step k holds
    source = np.maximum(instant - delay * every, 0)  # the step whose measurement it read
    step_of = jax.jit(jax.vmap(lambda q, dq, j: measure(jc.ChairState(q=q, dq=dq), sensing, j).q))
    expected = np.asarray(step_of(traj["q"][source], traj["dq"][source], source))
    np.testing.assert_array_equal(traj["q_meas"], expected)
    np.testing.assert_array_equal(traj["dq_meas"], traj["dq"][source])
    # The delayed reading with the controller's own clock t_k gives the held command.
    tau = control_at(controller_name, traj["q_meas"], traj["dq_meas"], traj["t"][instant])
    np.testing.assert_allclose(traj["tau"], tau, rtol=1e-12, atol=1e-12)
    # Zero-order hold: constant within each control period.
    blocks = traj["tau"].reshape(-1, every, traj["tau"].shape[1])
    np.testing.assert_array_equal(blocks, np.broadcast_to(blocks[:, :1], blocks.shape))


def test_delay_is_validated():
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="SimConfig.delay_periods"):
            jc.SimConfig(delay_periods=bad)


# --- friction ----------------------------------------------------------------------------


def dissipation(model_name, dq, b_w, b_p):
    """−b_w (θ̇_w − θ̇_b)² − b_p θ̇_p²: the axle and the joint turn relative to the body."""
    power = -b_w * (dq[..., 1] - dq[..., 0]) ** 2
    if model_name == "pendulum":
        power = power - b_p * dq[..., 2] ** 2
    return power


@pytest.mark.slow
@pytest.mark.parametrize("model_name", ["conventional", "pendulum"])
def test_friction_dissipates_energy_at_the_right_rate(model_name):
    model = jc.get_model(model_name)
    params = jc.TABLE_2.replace(b=0.1, J_b=0.3, b_w=0.7, b_p=0.4)
    rng = np.random.default_rng(0)
    q = jnp.asarray(rng.uniform(-np.pi, np.pi, (16, model.n_dof)))
    dq = jnp.asarray(rng.normal(0.0, 3.0, (16, model.n_dof)))
    zero = jnp.zeros(model.n_inputs)

    @jax.jit
    @jax.vmap
    def rate(q, dq):
        """dE/dt along the motion, by autodiff of the paper's T + U (no torque)."""
        ddq = model.acceleration(q, dq, zero, params)
        energy = lambda q_, dq_: jc.physics.total_energy(model, jc.ChairState(q=q_, dq=dq_), params)  # noqa: E731
        return jax.jvp(energy, (q, dq), (dq, ddq))[1]

    expected = dissipation(model_name, np.asarray(dq), 0.7, 0.4)
    np.testing.assert_allclose(rate(q, dq), expected, rtol=1e-9, atol=1e-9)
    assert np.all(expected < 0)
    np.testing.assert_allclose(
        jax.vmap(lambda v: model.friction_force(v, params) @ v)(dq), expected, rtol=1e-12
    )
    # Friction on the absolute wheel rate instead would be a different, wrong rate.
    wrong = -0.7 * np.asarray(dq)[:, 1] ** 2
    assert np.max(np.abs(wrong - expected)) > 1.0
    # M, H, G stay the paper's (friction is not in the Lagrangian).
    for a, b in zip(
        model.dynamics_terms(q[0], dq[0], params),
        model.dynamics_terms(q[0], dq[0], params.replace(b_w=0.0, b_p=0.0)),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)

    # Integrated over a free swing: E(T) − E(0) = ∫ dissipation dt.
    x0 = jc.ChairState(q=jnp.asarray(q[0]), dq=jnp.asarray(dq[0]))

    def body(s, _):
        s = jc.sim.plant_step(model, s, zero, params, DT)
        return s, (jc.physics.total_energy(model, s, params), s.dq)

    _, (energy, rates) = jax.jit(lambda x: jax.lax.scan(body, x, None, length=1000))(x0)
    power = dissipation(model_name, np.concatenate([np.asarray(dq[:1]), rates]), 0.7, 0.4)
    dissipated = np.sum((power[1:] + power[:-1]) / 2) * DT  # trapezoid, O(dt²)
    gained = float(energy[-1] - jc.physics.total_energy(model, x0, params))
    assert gained < -1.0
    np.testing.assert_allclose(gained, dissipated, rtol=1e-5)


# --- parameters, sweeps, variants ------------------------------------------------------------


@pytest.mark.slow
def test_rider_height_and_mass_sweep_with_realism_axes():
    """`l` with `delta_m_b` (a taller, heavier rider), friction and realism axes in one sweep;
    every point equals the single run (noise key fold_in(noise_seed, flat index))."""
    spec = jc.SweepSpec(
        controllers=("hsmc",),
        grid=(
            jc.GridAxis("l", 0.3, 0.36, 2),
            jc.GridAxis("delta_m_b", 0.0, 10.0, 2),
            jc.GridAxis("noise_theta_b", 0.0, 0.01, 2),
        ),
        fixed={"omega_d": 10.0, "b_w": 0.3},
        config=jc.SimConfig(T=0.2),
        realism=jc.Realism(tau_w_max=60.0, noise_seed=4),
    )
    assert spec.has_actuators and spec.has_noise
    ds = jc.run_sweep(spec, progress=False)
    assert set(jc.sim.METRIC_NAMES) <= set(ds.data_vars) and "saturated_fraction" in ds
    for controller in spec.controllers:
        for index, (l, dm, noise) in enumerate(
            [(0.3, 0.0, 0.0), (0.36, 10.0, 0.01), (0.36, 0.0, 0.01)]
        ):
            flat = [0, 7, 5][index]
            single = run_scenario(
                controller=controller,
                omega_d=10.0,
                delta_m_b=dm,
                plant_deltas={"l": l - 0.3, "b_w": 0.3},
                config=spec.config,
                record=False,
                actuators=jc.Actuators(tau_w_max=60.0),
                sensing=jc.Sensing(noise_theta_b=noise, key=jc.sim.sensing_key(4, flat)),
            )
            point = ds.sel(controller=controller, l=l, delta_m_b=dm, noise_theta_b=noise)
            for name in ("max_abs_theta_b", "peak_abs_tau_w", "energy_w", "saturated_fraction"):
                np.testing.assert_allclose(
                    float(point[name]), single.metrics[name], rtol=1e-9, err_msg=name
                )
    # A taller and heavier rider changes the outcome.
    hsmc = ds.sel(controller="hsmc", noise_theta_b=0.0)
    assert float(hsmc["max_abs_theta_b"].sel(l=0.36, delta_m_b=10.0)) != float(
        hsmc["max_abs_theta_b"].sel(l=0.3, delta_m_b=0.0)
    )


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"tau_w_max": -1.0}, "tau_w_max: must be >= 0"),
        ({"noise_dtheta_b": -0.1}, "noise_dtheta_b: must be >= 0"),
        ({"delay_periods": 1.5}, "delay_periods: must be an integer"),
        ({"noise_seed": -1}, "noise_seed: must be an integer"),
        ({"control_every": 7}, "control periods"),
        ({"fixed": {"tau_w_max": 60.0}}, "a realism option"),
    ],
)
def test_bad_realism_spec_refused(kwargs, needle):
    # A document: the config's and realism's names in the flat layout, moved by the reader.
    spec = {"grid": [{"name": "theta_b0", "start": 0.0, "stop": 0.1, "count": 2}], "T": 0.3}
    with pytest.raises(ValueError, match=needle):
        if "fixed" in kwargs:
            jc.SweepSpec(grid=(jc.GridAxis("theta_b0", 0.0, 0.1, 2),), **kwargs)
        else:
            jc.SweepSpec.from_dict({**spec, **kwargs})


def test_swept_negative_limit_refused_before_compute():
    spec = jc.SweepSpec(controllers=("hsmc",), grid=(jc.GridAxis("motor_lag", -0.1, 0.1, 3),))
    with pytest.raises(ValueError, match="Actuators.lag"):
        jc.run_sweep(spec, progress=False)


def test_variants_name_options_every_command_has():
    names = set(jc.studies.variants.VARIANTS)
    assert {"saturated", "noisy", "delayed", "friction", "motor_reaction", "realistic"} <= names
    from jaxchair.studies.reproduce import variant_options

    config, options = variant_options(jc.studies.variants.VARIANTS["realistic"], 20.0, 1e-3)
    assert config.control_every == 5 and config.delay_periods == 1
    realism = options["realism"]  # by name: run_scenario builds it with sim.build_run
    assert realism.motor_reaction and realism.plant_deltas["b_w"] > 0
    actuators, sensing, _ = realism.objects()
    assert float(actuators.tau_w_max) == 60.0 and actuators.lag > 0
    assert sensing.noise_theta_b > 0
    assert variant_options(None, 20.0, 1e-3) == (jc.SimConfig(), {})


# --- the command line ------------------------------------------------------------------------


@pytest.mark.slow
def test_simulate_cli_realism_options(capsys):
    argv = ["simulate", "--T", "0.2", "--tau-w-max", "30", "--tau-p-max", "2"]
    argv += ["--motor-lag", "0.01", "--noise", "theta_b=0.01", "--noise", "dtheta_b=0.05"]
    argv += ["--noise-seed", "3", "--control-every", "2", "--delay-periods", "1"]
    argv += ["--motor-reaction", "--param", "l=0.35", "--plant", "b_w=0.2"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    config = doc["config"]
    assert config["tau_w_max"] == 30.0 and config["motor_lag"] == 0.01 and config["seed"] == 3
    assert config["noise_dtheta_b"] == 0.05 and config["delay_periods"] == 1
    assert doc["params"]["l"] == 0.35 and doc["plant"] == {"b_w": 0.2}
    assert 0 < doc["metrics"]["saturated_fraction"] <= 1
    assert doc["metrics"]["peak_abs_tau_w"] <= 30.0
    assert main(argv) == 0  # the same seed: the same run
    assert json.loads(capsys.readouterr().out)["metrics"] == doc["metrics"]


BAD = [
    (["simulate", "--tau-w-max", "-1"], "must be >= 0"),
    (["simulate", "--tau-p-max", "nan"], "finite"),
    (["simulate", "--motor-lag", "-0.1"], "must be >= 0"),
    (["simulate", "--delay-periods", "1.5"], "not an integer"),
    (["simulate", "--delay-periods", "-1"], "must be >= 0"),
    (["simulate", "--noise", "theta_b=-0.1"], "Sensing.noise_theta_b"),
    (["simulate", "--noise", "zeta=0.1"], "unknown state 'zeta'"),
    (["simulate", "--noise", "theta_b"], "NAME=VALUE"),
    (["simulate", "--noise-seed", "-2"], "must be >= 0"),
    (["simulate", "--control-every", "7", "--T", "1"], "control periods"),
    (["reproduce", "--variant", "bumpy"], "invalid choice"),
    (["reproduce", "--variant", "delayed", "--T", "0.012"], "control periods"),
    (["sweep", "--theta-b0", "0:1:2", "--tau-w-max", "-5"], "Actuators.tau_w_max"),
    (["sweep", "--theta-b0", "0:1:2", "--motor-lag", "-1:1:3"], "Actuators.lag"),
    (["sweep", "--theta-b0", "0:1:2", "--noise", "zeta=0.1"], "unknown state"),
    (["sweep", "--theta-b0", "0:1:2", "--delay-periods", "x"], "not an integer"),
]


@pytest.mark.parametrize(("argv", "needle"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_realism_input_exits_2_with_one_line(capsys, tmp_path, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxchair: error:") and needle in lines[0]
    assert not (tmp_path / "jaxchair-results").exists()


@pytest.mark.slow
def test_sweep_cli_realism_axes(tmp_path):
    out = tmp_path / "sweep"
    argv = ["sweep", "--controllers", "qsmc", "--theta-b0", "0.2", "--T", "0.2", "--quiet"]
    argv += ["--tau-w-max", "20:60:2", "--noise", "theta_b=0.005", "--noise-seed", "2"]
    argv += ["--delay-periods", "1", "--axis", "b_w=0:0.5:2", "--out", str(out)]
    assert main(argv) == 0
    ds = jc.load_dataset(out)
    spec = jc.studies.sweep.spec_of(ds)
    assert spec.axes == ("tau_w_max", "b_w") and spec.realism.noise_theta_b == 0.005
    assert spec.realism.noise_seed == 2 and spec.config.delay_periods == 1 and spec.has_noise
    fraction = ds["saturated_fraction"].sel(controller="qsmc").values
    assert np.all(fraction[0] > fraction[1])  # a lower limit saturates more often
    assert ds["tau_w_max"].attrs["units"] == "N m"


@pytest.mark.slow
def test_reproduce_variant_writes_its_own_folder(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # By 0.3 s both chairs have asked for more than 60 N·m (HSMC at 0.25 s, QSMC at once).
    assert main(["reproduce", "--variant", "saturated", "--case", "1", "--T", "0.3"]) == 0
    capsys.readouterr()
    folder = tmp_path / "jaxchair-results" / "reproduce-saturated"
    assert not (tmp_path / "jaxchair-results" / "reproduce").exists()
    assert json.loads((folder / "variant.json").read_text())["tau_w_max"] == 60.0
    assert "Variant `saturated`" in (folder / "report.md").read_text()
    summary = json.loads((folder / "summary.json").read_text())["1"]
    for metrics in summary.values():
        assert metrics["peak_abs_tau_w"] <= 60.0 and metrics["saturated_fraction"] > 0


# --- the options codec (`Realism`) -------------------------------------------------------------

_MAGNITUDE = st.one_of(st.just(0.0), st.floats(0.0, 1e3, allow_nan=False))


@given(
    values=st.dictionaries(st.sampled_from(jc.sim.REALISM_FIELDS), _MAGNITUDE, max_size=5),
    seed=st.integers(0, 2**32 - 1),
    reaction=st.booleans(),
)
def test_realism_round_trips_through_its_names(values, seed, reaction):
    realism = jc.Realism(**values, noise_seed=seed, motor_reaction=reaction)
    assert jc.Realism.from_dict(realism.to_dict()) == realism
    # Only what differs from the paper's chair is named; the magnitudes are the per-run part.
    ideal = jc.Realism()
    assert set(realism.magnitudes) == {k for k, v in values.items() if v != getattr(ideal, k)}


@given(
    name=st.text(min_size=1, max_size=12).filter(
        lambda n: n not in {f.name for f in dataclasses.fields(jc.Realism)}
    )
)
def test_realism_refuses_an_unknown_name_naming_it(name):
    with pytest.raises(ValueError, match="unknown key"):
        jc.Realism.from_dict({name: 1.0})


@pytest.mark.parametrize(
    "values, message",
    [
        ({"tau_w_max": -1.0}, "tau_w_max"),
        ({"motor_lag": float("nan")}, "motor_lag"),
        ({"noise_theta_b": "0.1"}, "noise_theta_b"),
        ({"noise_seed": 2**32}, "noise_seed"),
        ({"motor_reaction": 1}, "motor_reaction"),
        ({"plant_deltas": {"mass": 1.0}}, "mass"),
    ],
)
def test_realism_refuses_bad_values_naming_the_option(values, message):
    with pytest.raises(ValueError, match=message):
        jc.Realism.from_dict(values)


def test_realism_objects_are_the_variants_and_the_sweeps():
    """One codec: the variant's objects are what the sweep's names give, lag included."""
    realistic = jc.studies.variants.VARIANTS["realistic"].realism
    actuators, sensing, push = realistic.objects(index=7)
    assert push is None
    assert (actuators.tau_w_max, actuators.tau_p_max, actuators.lag) == (60.0, 10.0, 0.01)
    same_act, same_sensing, _ = jc.sim.realism_objects(
        realistic.magnitudes, True, True, jc.sim.sensing_key(realistic.noise_seed, 7)
    )
    assert same_act == actuators
    assert jax.random.key_data(same_sensing.key).tolist() == (
        jax.random.key_data(sensing.key).tolist()
    )
    assert jc.Realism().objects() == (None, None, None)  # the paper's chair compiles none in


def test_realism_refuses_an_array_naming_the_option():
    with pytest.raises(ValueError, match="realism: tau_w_max: must be a number"):
        jc.Realism(tau_w_max=np.array([1.0, 2.0]))
    assert type(jc.Realism(tau_w_max=np.float64("inf")).tau_w_max) is float  # plain data
