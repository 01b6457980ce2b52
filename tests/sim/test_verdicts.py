"""SPEC's `tracking` verdict and each verdict's margin: the sign of a margin is its verdict.

The references are written here from SPEC's words, in NumPy, from the metrics a run
accumulates; the library judges them in `jaxchair.sim.verdict_margins`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jaxchair as jc
from jaxchair.sim._metrics import verdict_margins

CONFIG = jc.SimConfig(T=2.0)


def _spec_tracking(balanced: np.ndarray, speed_error: np.ndarray, omega_d: np.ndarray):
    """SPEC: balanced, and at the end |θ̇_w − ω_d| ≤ 0.1 |ω_d| + 0.5 rad/s."""
    return balanced & (np.abs(speed_error) <= 0.1 * np.abs(omega_d) + 0.5)


@pytest.fixture(scope="module")
def batch() -> dict[str, np.ndarray]:
    """QSMC over tilts and speeds with tight torque limits: falls, overruns, balanced runs
    on and off speed, saturated and unsaturated ones."""
    model, controller = jc.pendulum(), jc.qsmc()
    actuators = jc.Actuators(tau_w_max=60.0, tau_p_max=8.0)

    def run(theta_b0, omega_d):
        scenario = jc.make_scenario(
            model, theta_b0=theta_b0, omega_d=omega_d, delta_m_b=-10.0, actuators=actuators
        )
        return jc.simulate(model, controller, scenario, config=CONFIG, record=False).metrics

    theta, omega = np.meshgrid(np.linspace(-0.5, 0.5, 11), np.linspace(0.0, 12.0, 7))
    metrics = jax.jit(jax.vmap(run))(jnp.asarray(theta.ravel()), jnp.asarray(omega.ravel()))
    out = {name: np.asarray(getattr(metrics, name)) for name in jc.sim.METRIC_NAMES}
    out["omega_d"] = omega.ravel()
    return out


@pytest.mark.slow
def test_batch_covers_both_sides_of_every_verdict(batch):
    for name in ("fell", "balanced", "tracking"):
        assert batch[name].any() and not batch[name].all(), name
    assert (batch["balanced"] & ~batch["tracking"]).any(), "no balanced run off speed"
    assert (batch["saturated_fraction"] > 0).any() and (batch["saturated_fraction"] == 0).any()


@pytest.mark.slow
def test_tracking_is_specs_definition(batch):
    want = _spec_tracking(batch["balanced"], batch["final_speed_error"], batch["omega_d"])
    np.testing.assert_array_equal(batch["tracking"], want)


@pytest.mark.slow
def test_each_margin_has_its_verdicts_sign(batch):
    np.testing.assert_array_equal(batch["margin_fall"] <= 0, batch["fell"])
    np.testing.assert_array_equal(batch["margin_balanced"] > 0, batch["balanced"])
    np.testing.assert_array_equal(batch["margin_tracking"] >= 0, batch["tracking"])
    np.testing.assert_array_equal(batch["margin_pendulum"] < 0, batch["pendulum_overrun"])
    np.testing.assert_array_equal(batch["margin_torque"] < 0, batch["saturated_fraction"] > 0)
    assert not batch["invalid_input"].any()
    for name in ("margin_fall", "margin_balanced", "margin_tracking", "margin_torque"):
        assert np.all(np.isfinite(batch[name])), name


@pytest.mark.slow
def test_margins_are_fractions_of_their_thresholds(batch):
    """The fall margin from the largest pitch, the torque margin from the command's peak."""
    c = CONFIG
    alive = ~batch["diverged"]
    np.testing.assert_allclose(
        batch["margin_fall"][alive], 1 - batch["max_abs_theta_b"][alive] / c.theta_fall
    )
    speed = 1 - np.abs(batch["final_speed_error"]) / (0.1 * np.abs(batch["omega_d"]) + 0.5)
    assert np.all(batch["margin_tracking"] <= speed + 1e-15)
    assert np.all(batch["margin_tracking"] <= batch["margin_balanced"])


@pytest.mark.slow
def test_unlimited_actuators_have_full_torque_margin():
    model, controller = jc.conventional(), jc.hsmc()
    scenario = jc.make_scenario(model, theta_b0=0.1, omega_d=2.0)
    m = jc.simulate(model, controller, scenario, config=jc.SimConfig(T=0.05), record=False)
    assert float(m.metrics.margin_torque) == 1.0


_real = st.floats(-1e3, 1e3, allow_nan=False)


@given(
    fell=st.booleans(),
    diverged=st.booleans(),
    max_b=st.floats(0, 3),
    max_p=st.floats(0, 4),
    final_b=_real,
    final_db=_real,
    error=_real,
    omega_d=st.floats(-30, 30),
    ratio=st.floats(0, 5),
)
def test_margin_signs_hold_for_any_outcome(
    fell, diverged, max_b, max_p, final_b, final_db, error, omega_d, ratio
):
    """Whatever a run accumulated (consistent as SPEC defines a fall), each margin's sign
    is its verdict, and the judged `balanced` and `tracking` are SPEC's."""
    c = jc.SimConfig()
    fell = fell or diverged or max_b >= c.theta_fall
    if not fell:
        max_b = min(max_b, np.nextafter(c.theta_fall, 0))
    elif not diverged:
        max_b = max(max_b, c.theta_fall)
    out = verdict_margins(
        np.bool_(fell),
        np.bool_(diverged),
        max_b,
        max_p,
        final_b,
        final_db,
        error,
        omega_d,
        ratio,
        c,
        xp=np,
    )
    balanced = (
        not fell
        and abs(final_b) < c.balance_theta_b
        and abs(final_db) < c.balance_dtheta_b
        and not max_p > c.theta_p_max
    )
    assert bool(out["balanced"]) == balanced
    assert bool(out["tracking"]) == bool(_spec_tracking(balanced, error, omega_d))
    assert (out["margin_fall"] <= 0) == fell
    assert (out["margin_pendulum"] < 0) == (max_p > c.theta_p_max)
    assert (out["margin_torque"] < 0) == (ratio > 1)
    # The boundary value 0 is measure-zero; off it the compound margins have the sign too.
    if out["margin_balanced"] != 0:
        assert (out["margin_balanced"] > 0) == balanced
    if out["margin_tracking"] != 0:
        assert (out["margin_tracking"] > 0) == bool(out["tracking"])


@pytest.mark.slow
def test_hsmc_under_a_leaning_rider_stays_up_but_races_off():
    """Issue 23's runaway: HSMC at Δm_b = 0 with a 0.05 rad lean, ω_d = 4 rad/s, T = 20 s
    stays up with a settled pitch rate at about 89.6 rad/s, 23 m/s: what the lean study
    once called surviving is no `tracking`."""
    jax.config.update("jax_enable_x64", True)
    model, controller = jc.conventional(), jc.hsmc()
    scenario = jc.make_scenario(
        model, theta_b0=0.0, omega_d=4.0, plant_deltas={"lean": 0.05}, dtype=jnp.float64
    )
    m = jc.simulate(model, controller, scenario, record=False).metrics
    assert not bool(m.fell) and abs(float(m.final_dtheta_b)) < 0.05
    assert not bool(m.tracking)
    assert float(m.final_dtheta_w) == pytest.approx(89.6, abs=0.1)
    assert float(m.margin_tracking) < -50  # 85.6 rad/s off a 0.9 rad/s band
