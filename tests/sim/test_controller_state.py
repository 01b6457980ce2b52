"""A controller's own state (`Controller.init_state`, `SimCarry.controller_state`): made once
per run, advanced at control instants only, held in between, per scenario under `vmap`,
and carried through tune's checkpointed segments and the sweep engine's lane refills."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxchair as jc
from jaxchair._pytree import pytree_dataclass
from jaxchair.sim import closed_loop
from jaxchair.sim._metrics import METRIC_NAMES
from jaxchair.studies import tune as tune_lib
from jaxchair.studies.engine import Engine
from jaxchair.studies.spec import GridAxis, SweepSpec
from jaxchair.studies.sweep import sample_points

DT = 1e-3
N = 60
CM = jc.get_model("conventional")


@pytree_dataclass
class ToyGains:
    """A PD law on the pitch, τ_w = k θ_b + d θ̇_b, with a pitch integrator."""

    k: float = 400.0
    d: float = 60.0


def toy_init_state(measured, nominal, reference, gains):
    zero = jnp.zeros_like(measured.q[0])
    return {"count": jnp.zeros((), jnp.int32), "t_prev": zero, "pitch_integral": zero}


def toy_control(state, t, reference, nominal, gains, memory):
    """Counts its calls, keeps the time of the last one and integrates the pitch reading."""
    integral = memory["pitch_integral"] + (t - memory["t_prev"]) * state.q[0]
    torques = jnp.stack([gains.k * state.q[0] + gains.d * state.dq[0] + 10.0 * integral])
    diagnostics = {
        "calls_before": memory["count"].astype(state.q.dtype),
        "t_prev": memory["t_prev"],
        "pitch_integral": integral,
    }
    new = {"count": memory["count"] + 1, "t_prev": t + 0 * integral, "pitch_integral": integral}
    return torques, diagnostics, new


TOY = jc.Controller(
    name="toy",
    model="conventional",
    gains_type=ToyGains,
    control=toy_control,
    diagnostic_names=("calls_before", "t_prev", "pitch_integral"),
    init_state=toy_init_state,
)


def final_carry(controller, scenario, config):
    """The closed loop's carry after `config.n_steps` steps, and the recorded trajectory."""
    sim = closed_loop(CM, controller, config)
    gains = controller.default_gains

    def body(carry, _):
        return sim.step(carry, scenario, gains)

    return jax.lax.scan(body, sim.init(scenario, gains), None, length=config.n_steps)


@pytest.mark.parametrize(("every", "delay"), [(1, 0), (5, 0), (3, 2)])
def test_state_advances_at_control_instants_only(every, delay):
    """With any control period and delay, step k holds the state of its control instant
    j = every ⌊k / every⌋: the calls before it number k // every, and the last one was at
    t_{j − every}; the final state counts every control instant of the run once."""
    config = jc.SimConfig(T=N * DT, dt=DT, control_every=every, delay_periods=delay)
    scenario = jc.make_scenario(CM, 0.1, 5.0, dtype=jnp.float64)
    carry, record = jax.jit(lambda s: final_carry(TOY, s, config))(scenario)
    k = np.arange(N)
    np.testing.assert_array_equal(record["calls_before"], k // every)
    last = np.maximum(k // every - 1, 0) * every * DT  # 0 before the first call
    np.testing.assert_allclose(record["t_prev"], last, rtol=0, atol=1e-12)
    assert int(carry.controller_state["count"]) == -(-N // every)
    # The integral is of the readings the controller got, at its own instants.
    seen = record["q_meas"][:, 0] if delay else record["q"][:, 0]
    instants = k[k % every == 0]
    steps = np.diff(instants, prepend=0) * DT
    np.testing.assert_allclose(
        record["pitch_integral"][instants], np.cumsum(steps * seen[instants]), rtol=1e-12
    )


def test_a_stateless_controller_carries_no_state():
    """HSMC's carry has no controller state: the loop it compiles is the one it had."""
    scenario = jc.make_scenario(CM, 0.1, 5.0, dtype=jnp.float64)
    sim = closed_loop(CM, jc.get_controller("hsmc"), jc.SimConfig(T=N * DT))
    carry = jax.eval_shape(sim.init, scenario, jc.HSMCGains())
    assert carry.controller_state is None
    assert jax.eval_shape(sim.step, carry, scenario, jc.HSMCGains())[0].controller_state is None


@pytest.mark.slow
def test_each_scenario_has_its_own_state_under_vmap():
    """A batch of a healthy run, a falling one and one whose reading is NaN: each lane's
    controller state and metrics are its run's alone, and nothing NaN reaches the others."""
    config = jc.SimConfig(T=N * DT, dt=DT, control_every=2, theta_fall=0.4)

    def run(theta_b0, k):  # traced: a NaN tilt is flagged, not refused
        scenario = jc.make_scenario(CM, theta_b0, 5.0, dtype=jnp.float64)
        return jc.simulate(CM, TOY, scenario, ToyGains(k=k), config=config)

    # Healthy; pushed over by a destabilizing gain; a NaN reading.
    thetas, ks = jnp.array([0.1, 0.39, jnp.nan]), jnp.array([400.0, -4000.0, 400.0])
    single = jax.jit(run)
    alone = [single(th, k) for th, k in zip(thetas, ks, strict=True)]
    together = jax.jit(jax.vmap(run))(thetas, ks)
    for i, one in enumerate(alone):
        np.testing.assert_allclose(
            together.trajectory["pitch_integral"][i],
            one.trajectory["pitch_integral"],
            rtol=1e-12,
        )
        np.testing.assert_array_equal(
            together.trajectory["calls_before"][i], one.trajectory["calls_before"]
        )
    assert np.isfinite(together.trajectory["pitch_integral"][:2]).all()
    assert bool(together.metrics.fell[1]) and not bool(together.metrics.fell[0])


@functools.cache
def _lqi_cost(controller_name, config):
    controller = jc.get_controller(controller_name)
    model = jc.get_model(controller.model)

    def cost(gains, scenario):
        return tune_lib.scenario_cost(
            model, controller, scenario, gains, tune_lib.TuneObjective(), config, 10
        )

    return model, controller, jax.jit(jax.value_and_grad(cost, has_aux=True))


@pytest.mark.slow
def test_tune_cost_runs_the_stateful_loop_through_checkpoints():
    """`scenario_cost` (checkpointed segments of the closed loop) with LQI: its metrics are
    `simulate`'s, and its gradient in the weights is finite and not zero."""
    config = jc.SimConfig(T=0.2, dt=DT, control_every=2)
    model, controller, cost = _lqi_cost("lqi_cm", config)
    scenario = jc.make_scenario(model, 0.2, 10.0, 10.0, dtype=jnp.float64)
    gains = jax.tree_util.tree_map(jnp.float64, controller.default_gains)
    (value, metrics), grad = cost(gains, scenario)
    direct = jc.simulate(model, controller, scenario, gains, config, record=False).metrics
    np.testing.assert_allclose(
        np.asarray(metrics.final_speed_error), np.asarray(direct.final_speed_error), rtol=1e-12
    )
    leaves = np.array([float(g) for g in jax.tree_util.tree_leaves(grad)])
    assert np.isfinite(float(value)) and np.isfinite(leaves).all() and (leaves != 0).any()


@pytest.mark.slow
def test_lane_refill_starts_a_fresh_controller_state():
    """The sweep engine's early exit refills a retired lane with a new scenario, whose LQI
    integrator must start at zero: few lanes, refilled many times, give every metric of
    the same lanes run once with a lane per scenario, bit for bit."""
    spec = SweepSpec(
        controllers=("lqi_pm",),
        grid=(GridAxis("theta_b0", -1.4, 1.4, 9), GridAxis("delta_m_b", 0.0, 40.0, 2)),
        fixed={"omega_d": 10.0},
        config=jc.SimConfig(T=1.0),
    )
    points = sample_points(spec)
    n, steps = spec.n_points, spec.config.n_steps
    refilled = Engine(spec, n, jax.devices()[:1], lanes=4, segment=50)
    one_pass = Engine(spec, n, jax.devices()[:1], lanes=n, segment=steps)
    a, b = refilled.run("lqi_pm", points), one_pass.run("lqi_pm", points)
    assert [m for m in METRIC_NAMES if not np.array_equal(a[m], b[m], equal_nan=True)] == []
    assert a["fell"].any() and (~a["fell"]).any()  # lanes did retire early and refill
    assert refilled.lane_steps < one_pass.lane_steps
