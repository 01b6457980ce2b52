"""The paper's cases against SPEC's reference values (float64, dt = 1 ms, T = 20 s).

The reference numbers come from an independent implementation (SPEC, "Reference values");
agreement to 1e-3 relative is expected. Case 2 is *not* what the paper reports: SPEC
records what the simulation shows, and so do these tests.
"""

import jax
import numpy as np
import pytest

import jaxchair as jc

CONFIG = jc.SimConfig(T=20.0, dt=1e-3)

# SPEC's table: max|θ_b|, peak|τ_w| (N·m), peak|P_w| (W), θ̇_w(20 s).
REFERENCE = {
    "hsmc": {
        "max_abs_theta_b": 0.2732,
        "peak_abs_tau_w": 76.67,
        "peak_abs_power_w": 858.0,
        "final_dtheta_w": 20.419,
    },
    "qsmc": {
        "max_abs_theta_b": 0.2000,
        "peak_abs_tau_w": 63.69,
        "peak_abs_power_w": 337.8,
        "final_dtheta_w": 20.492,
    },
}
PAIRING = {"hsmc": "conventional", "qsmc": "pendulum"}
# SPEC: with Δm_b = +20 kg the PM chair falls at t ≈ 1.06 s, the CM chair at t ≈ 13.8 s.
# Tolerance: ±0.02 s, but SPEC quotes the CM time to one decimal only, so there it is
# ±0.05 s (half a unit of the last quoted digit; this implementation gives 13.842 s).
T_FALL_PLUS_20 = {"hsmc": (13.8, 0.05), "qsmc": (1.06, 0.02)}


@pytest.fixture(scope="module", params=["hsmc", "qsmc"])
def runs(request):
    """Case 1, Case 2 (Δm_b = +20 kg) and Case 2 with Δm_b = −20 kg; one compile each."""
    controller = jc.get_controller(request.param)
    model = jc.get_model(PAIRING[request.param])
    run = jax.jit(lambda s: jc.simulate(model, controller, s, config=CONFIG, record=True))
    case_2 = jc.PAPER_CASES[2]
    scenarios = {
        "case1": jc.make_scenario(model, **jc.PAPER_CASES[1]),
        "case2": jc.make_scenario(model, **case_2),
        "case2_minus": jc.make_scenario(model, **dict(case_2, delta_m_b=-20.0)),
    }
    results = {}
    for key, scenario in scenarios.items():
        assert scenario.initial.q.dtype == np.float64
        result = run(scenario)
        results[key] = (jc.sim.metrics_to_python(result.metrics), result.trajectory)
    return request.param, results


def test_paper_cases_are_specs():
    assert jc.PAPER_CASES[1] == {"theta_b0": 0.2, "omega_d": 20.0, "delta_m_b": 0.0}
    assert jc.PAPER_CASES[2] == {"theta_b0": 0.1, "omega_d": 10.0, "delta_m_b": 20.0}


@pytest.mark.slow
def test_case_1_reference_table(runs):
    name, results = runs
    metrics, _ = results["case1"]
    assert not metrics["fell"] and not metrics["diverged"]
    assert metrics["balanced"]
    for key, expected in REFERENCE[name].items():
        assert metrics[key] == pytest.approx(expected, rel=1e-3), key


@pytest.mark.slow
def test_case_1_pendulum_range(runs):
    name, results = runs
    metrics, traj = results["case1"]
    if name == "hsmc":  # no pendulum: its metrics are identically zero
        assert metrics["max_abs_theta_p"] == 0.0
        assert metrics["peak_abs_tau_p"] == 0.0 and metrics["energy_p"] == 0.0
        return
    theta_p = np.asarray(traj["q"])[:, 2]
    # SPEC: θ_p stays within [−0.195, 0.081] rad (the bounds are reached, to 1e-3).
    assert theta_p.min() == pytest.approx(-0.195, abs=1e-3)
    assert theta_p.max() == pytest.approx(0.081, abs=1e-3)
    assert metrics["max_abs_theta_p"] == pytest.approx(0.195, abs=1e-3)
    assert not metrics["pendulum_overrun"]


@pytest.mark.slow
def test_case_1_metrics_match_trajectory(runs):
    """The scan-carried metrics equal the same numbers computed from the trajectory."""
    name, results = runs
    metrics, traj = results["case1"]
    tau, dq, q = (np.asarray(traj[k]) for k in ("tau", "dq", "q"))
    assert metrics["peak_abs_tau_w"] == pytest.approx(np.max(np.abs(tau[:, 0])), rel=1e-12)
    power_w = tau[:, 0] * dq[:, 1]
    assert metrics["peak_abs_power_w"] == pytest.approx(np.max(np.abs(power_w)), rel=1e-12)
    assert metrics["energy_w"] == pytest.approx(np.sum(np.abs(power_w)) * 1e-3, rel=1e-10)
    speed_error = dq[:, 1] - 20.0
    assert metrics["rms_speed_error"] == pytest.approx(np.sqrt(np.mean(speed_error**2)), rel=1e-10)
    # max|θ_b| includes the final state (after the last sample).
    assert metrics["max_abs_theta_b"] >= np.max(np.abs(q[:, 0]))
    unsettled = np.nonzero(np.abs(q[:, 0]) > 0.02)[0]
    assert metrics["settling_time"] == pytest.approx(unsettled[-1] * 1e-3, abs=1e-9)


@pytest.mark.slow
def test_case_2_plus_20_falls(runs):
    name, results = runs
    metrics, traj = results["case2"]
    assert metrics["fell"] and not metrics["diverged"] and not metrics["balanced"]
    t_fall, tol = T_FALL_PLUS_20[name]
    assert metrics["t_fall"] == pytest.approx(t_fall, abs=tol)
    alive = np.asarray(traj["alive"])
    # alive flips exactly once, one step after the fall's sample instant.
    first_dead = int(np.argmin(alive))
    assert np.all(alive[:first_dead]) and not np.any(alive[first_dead:])
    assert metrics["t_fall"] == pytest.approx(first_dead * 1e-3, abs=1e-9)
    assert abs(np.asarray(traj["q"])[first_dead, 0]) >= np.pi / 2
    assert metrics["max_abs_theta_b"] >= np.pi / 2


@pytest.mark.slow
def test_case_2_minus_20_holds(runs):
    name, results = runs
    metrics, traj = results["case2_minus"]
    assert metrics["balanced"] and not metrics["fell"]
    assert np.isnan(metrics["t_fall"])
    assert abs(metrics["final_dtheta_w"] - 10.0) < 1.0
    if name == "qsmc":
        assert metrics["max_abs_theta_p"] <= 0.28
        assert np.max(np.abs(np.asarray(traj["q"])[:, 2])) <= 0.28
