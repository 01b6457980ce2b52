"""A user's own stages, built from public names only, run through `simulate`."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxchair.control import qsmc
from jaxchair.physics import ChairState, pendulum
from jaxchair.sim import (
    Actuators,
    Sensing,
    SimConfig,
    chain,
    delay,
    lag,
    make_scenario,
    noise,
    saturation,
    simulate,
    stateless,
)

MODEL, CONTROLLER = pendulum(), qsmc()


def _scenario(**options):
    return make_scenario(MODEL, theta_b0=0.1, omega_d=5.0, dtype=jnp.float64, **options)


@pytest.mark.slow
def test_identity_stages_are_bitwise_no_stages():
    config = SimConfig(T=0.5)
    same = stateless(lambda x, tick: x)

    def run(**paths):
        return jax.jit(lambda s: simulate(MODEL, CONTROLLER, s, config=config, **paths))(
            _scenario()
        )

    paper, ours = run(), run(sensor=chain(same), actuator=chain(same))
    for name in ("q", "dq", "tau"):
        np.testing.assert_array_equal(ours.trajectory[name], paper.trajectory[name])
    for field in dataclasses.fields(paper.metrics):
        want = getattr(paper.metrics, field.name)
        np.testing.assert_array_equal(getattr(ours.metrics, field.name), want, err_msg=field.name)


def test_a_wheel_speed_bias_shifts_the_speed_the_controller_holds():
    """QSMC drives the speed it reads towards ω_d: read b too fast, the chair's true speed
    trails the unbiased run's by b (within 5 % at 12 s, both still converging)."""
    config = SimConfig(T=12.0)

    def final_speed(bias):
        def read(x, tick):
            return ChairState(q=x.q, dq=x.dq.at[1].add(bias))

        run = simulate(
            MODEL, CONTROLLER, _scenario(), config=config, record=False, sensor=stateless(read)
        )
        return run.final_state.dq[1], run.metrics.balanced

    speeds, balanced = jax.jit(jax.vmap(final_speed))(jnp.array([0.0, 0.5]))
    assert bool(np.all(balanced))
    assert float(speeds[1] - speeds[0]) == pytest.approx(-0.5, rel=0.05)


@pytest.mark.slow
def test_a_chain_given_beside_the_scenarios_own_options_is_refused():
    sensing = Sensing(noise_theta_b=0.01, key=0)
    config = SimConfig(T=0.01)
    with pytest.raises(ValueError, match="sensor chain given replaces"):
        simulate(
            MODEL, CONTROLLER, _scenario(sensing=sensing), config=config, sensor=noise(sensing)
        )
    actuators = Actuators(tau_w_max=50.0)
    with pytest.raises(ValueError, match="actuator chain given replaces"):
        simulate(
            MODEL,
            CONTROLLER,
            _scenario(actuators=actuators),
            config=config,
            actuator=chain(saturation(actuators), lag(actuators, config.dt)),
        )
    # A function of the scenario composes with its options: noise, then delay.
    out = simulate(
        MODEL,
        CONTROLLER,
        _scenario(sensing=sensing),
        config=config,
        sensor=lambda s: chain(noise(s.sensing), delay(2)),
    )
    assert "q_meas" in out.trajectory
