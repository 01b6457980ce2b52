"""Non-physical inputs under jit / vmap: `invalid_input` voids the verdict, elementwise.

The eager path refuses a bad concrete value (ValueError naming the field); a traced one
reaches the compiled run, whose metrics must then say `invalid_input` with no verdict,
while the valid scenarios beside it in the batch keep their numbers bit for bit. Each
compiled program is built once (fixed shapes, only values vary), so hypothesis examples
do not recompile.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxchair._pytree import as_dict
from jaxchair.control import HSMCGains, QSMCGains, get_controller
from jaxchair.physics import get_model
from jaxchair.physics._params import TABLE_2
from jaxchair.sim import (
    Actuators,
    Push,
    Sensing,
    SimConfig,
    check_push_timing,
    input_validity,
    make_scenario,
    sensing_key,
    simulate,
)

CONFIG = SimConfig(T=0.01)
N = 6
CONVENTIONAL = get_model("conventional")
HSMC = get_controller("hsmc")
KEY = sensing_key(0)

# Each input's valid value, the values drawn for it (valid ones, the eager rules' edges: 0
# where > 0 is required, one step for a push; and what no chair has: negative, NaN, inf),
# and a range drawn from as well, across the edges.
FIELDS: dict[str, tuple[float, list[float], tuple[float, float]]] = {
    "theta_b0": (0.1, [0.1, -0.3, math.nan, math.inf], (-0.5, 0.5)),
    "delta_m_b": (0.0, [0.0, 20.0, -47.9, -48.0, -100.0, math.nan], (-60.0, 40.0)),
    "dl": (0.0, [0.0, 0.1, -0.3, -0.5], (-0.4, 0.2)),
    "slope": (0.0, [0.0, 0.1, 1.6, -1.6], (-1.6, 1.6)),
    "c1": (1.5, [1.5, 0.3, 0.0, -1.0, math.inf], (-1.0, 3.0)),
    "k1": (1.0, [1.0, 0.0, -0.5], (-1.0, 2.0)),
    "tau_w_max": (math.inf, [math.inf, 50.0, 0.0, -5.0, math.nan], (-10.0, 100.0)),
    "lag": (0.0, [0.0, 0.02, -0.01], (-0.01, 0.05)),
    "noise": (0.0, [0.0, 0.01, -0.01], (-0.01, 0.02)),
    "force": (0.0, [0.0, 100.0, 5000.0, math.nan], (-200.0, 200.0)),
    "duration": (0.0, [0.0, 1e-4, 1e-3, 0.005, -0.01], (0.0, 0.003)),
}
VALID_ROW = {name: valid for name, (valid, _, _) in FIELDS.items()}


def _scenario(p):
    return make_scenario(
        CONVENTIONAL,
        theta_b0=p["theta_b0"],
        delta_m_b=p["delta_m_b"],
        plant_deltas={"l": p["dl"], "slope": p["slope"]},
        actuators=Actuators(tau_w_max=p["tau_w_max"], lag=p["lag"]),
        sensing=Sensing(noise_theta_b=p["noise"], key=KEY),
        push=Push(force=p["force"], start=0.0, duration=p["duration"]),
    )


def _gains(p):
    return HSMCGains(c1=p["c1"], k1=p["k1"])


@functools.cache
def batch_run():
    """HSMC with every realism option, vmapped and jitted: compiled once for the module."""

    def one(p):
        return simulate(CONVENTIONAL, HSMC, _scenario(p), _gains(p), CONFIG, record=False).metrics

    return jax.jit(jax.vmap(one))


def run(rows: list[dict[str, float]]) -> dict[str, np.ndarray]:
    columns = {k: jnp.asarray([r[k] for r in rows], dtype=jnp.float64) for k in FIELDS}
    return {k: np.asarray(v) for k, v in as_dict(batch_run()(columns)).items()}


def eager_valid(row: dict[str, float]) -> bool:
    """What the eager path says: the constructors and `simulate`'s push check accept it."""
    try:
        _scenario(row)
        _gains(row)
        check_push_timing({"push_force": row["force"], "push_duration": row["duration"]}, CONFIG.dt)
    except ValueError:
        return False
    return True


def assert_voided(metrics: dict[str, np.ndarray], rows: np.ndarray) -> None:
    for name, value in metrics.items():
        if name == "invalid_input":
            assert value[rows].all()
        elif value.dtype == np.bool_:
            assert not value[rows].any(), name
        else:
            assert np.isnan(value[rows]).all(), name


row_strategy = st.fixed_dictionaries(
    {k: st.sampled_from(special) | st.floats(*span) for k, (_, special, span) in FIELDS.items()}
)


@pytest.mark.slow
@settings(max_examples=25)
@given(rows=st.lists(row_strategy, min_size=N, max_size=N))
def test_flag_is_the_eager_verdict_and_spares_the_valid_neighbours(rows):
    valid = np.array([eager_valid(r) for r in rows])
    metrics = run(rows)
    np.testing.assert_array_equal(metrics["invalid_input"], ~valid)
    assert_voided(metrics, ~valid)
    # The same batch with its invalid scenarios replaced by a valid one: the valid
    # scenarios' numbers are the same bits (no NaN or inf crosses lanes).
    clean = run([r if ok else VALID_ROW for r, ok in zip(rows, valid, strict=True)])
    assert not clean["invalid_input"].any()
    for name, value in metrics.items():
        np.testing.assert_array_equal(value[valid], clean[name][valid], err_msg=name)


@pytest.mark.slow
def test_the_issues_cases_under_jit_are_invalid():
    """A 5000 N push of 0.1 ms (missed whole by RK4), tau_w_max = -5, a negative mass."""
    rows = [
        VALID_ROW,
        {**VALID_ROW, "force": 5000.0, "duration": 1e-4},
        {**VALID_ROW, "tau_w_max": -5.0},
        {**VALID_ROW, "delta_m_b": -100.0},
        {**VALID_ROW, "c1": -1.0},
        {**VALID_ROW, "force": 5000.0, "duration": 1e-3},  # one step: valid
    ]
    metrics = run(rows)
    np.testing.assert_array_equal(metrics["invalid_input"], [0, 1, 1, 1, 1, 0])
    assert_voided(metrics, np.array([0, 1, 1, 1, 1, 0], bool))
    assert metrics["max_abs_theta_b"][5] > metrics["max_abs_theta_b"][0]  # the push acted
    for row in rows[1:5]:
        assert not eager_valid(row)


def test_eager_path_still_refuses_naming_the_field():
    with pytest.raises(ValueError, match="push_duration"):
        simulate(
            CONVENTIONAL,
            HSMC,
            make_scenario(CONVENTIONAL, push=Push(force=5000.0, duration=1e-4)),
            config=CONFIG,
        )
    with pytest.raises(ValueError, match="Actuators.tau_w_max"):
        Actuators(tau_w_max=-5.0)
    with pytest.raises(ValueError, match="QSMCGains.c1"):
        QSMCGains(c1=-1.0)
    with pytest.raises(ValueError, match="m_b"):
        make_scenario(CONVENTIONAL, delta_m_b=-100.0)


def test_input_validity_alone_under_vmap():
    """The flag is a plain traceable function of the inputs: one per scenario."""
    rows = [VALID_ROW, {**VALID_ROW, "k1": -0.5}, {**VALID_ROW, "lag": -0.01}]
    columns = {k: jnp.asarray([r[k] for r in rows]) for k in FIELDS}
    ok = jax.jit(jax.vmap(lambda p: input_validity(HSMC, _scenario(p), _gains(p), CONFIG)))(columns)
    np.testing.assert_array_equal(ok, [True, False, False])


@functools.cache
def qsmc_run():
    pendulum, qsmc = get_model("pendulum"), get_controller("qsmc")
    config = SimConfig(T=0.002)

    def one(c1):
        gains = QSMCGains(c1=c1)
        scenario = make_scenario(pendulum)
        return simulate(pendulum, qsmc, scenario, gains, config, record=False).metrics

    return jax.jit(jax.vmap(one))


@pytest.mark.slow
def test_negative_qsmc_gain_under_jit_is_invalid():
    metrics = qsmc_run()(jnp.array([1.0, -1.0, 0.0]))
    np.testing.assert_array_equal(metrics.invalid_input, [False, True, True])
    assert np.isfinite(metrics.max_abs_theta_b[0])
    assert np.isnan(metrics.max_abs_theta_b[1:]).all()


@pytest.mark.slow
def test_lqr_over_negative_body_masses_is_not_balanced():
    """The issue's sweep: lqr_cm over Δm_b from −47.9 to −400 kg reported 120 of 120
    balanced. Only −47.9 (m_b = 0.1 kg) is a chair. Started upright and at rest, a run
    stays there whatever its mass, so without the flag every one would be balanced."""
    lqr = get_controller("lqr_cm")
    config = SimConfig(T=0.002)

    def one(d):
        scenario = make_scenario(CONVENTIONAL, theta_b0=0.0, omega_d=0.0, delta_m_b=d)
        return simulate(CONVENTIONAL, lqr, scenario, config=config, record=False).metrics

    deltas = jnp.linspace(-47.9, -400.0, 120)
    metrics = jax.jit(jax.vmap(one))(deltas)
    assert metrics.balanced[0] and not metrics.invalid_input[0]
    assert metrics.invalid_input[1:].all()
    assert not metrics.balanced[1:].any() and not metrics.tracking[1:].any()


@pytest.mark.parametrize("dtype", [jnp.float16, jnp.bfloat16, jnp.int32, jnp.int64, "float16"])
def test_low_precision_and_integer_dtypes_are_refused(dtype):
    with pytest.raises(ValueError, match="float32 or float64"):
        make_scenario(CONVENTIONAL, dtype=dtype)


def test_float64_without_x64_is_refused(tmp_path):
    """Without x64, JAX computes float64 in float32: refused, not recorded as float64."""
    from jaxchair.studies.engine import _dtype
    from jaxchair.studies.spec import SweepSpec
    from jaxchair.studies.sweep import run_sweep

    spec = SweepSpec(controllers=("hsmc",), points={"theta_b0": (0.1,)}, config=CONFIG)
    with jax.enable_x64(False):
        with pytest.raises(ValueError, match="jax_enable_x64"):
            make_scenario(CONVENTIONAL, dtype=jnp.float64)
        with pytest.raises(ValueError, match="precision float64 needs.*jax_enable_x64"):
            run_sweep(spec, out=tmp_path / "run")
        assert not (tmp_path / "run").exists()  # refused before run.json is written
        assert _dtype(dataclasses.replace(spec, precision="float32")) == jnp.float32
        assert make_scenario(CONVENTIONAL).initial.q.dtype == jnp.float32


def test_batch_shapes_that_do_not_match_are_refused_naming_the_field():
    with pytest.raises(ValueError, match=r"plant_deltas\['l'\].*shape \(2,\)"):
        make_scenario(CONVENTIONAL, plant_deltas={"l": np.array([0.1, 0.2])})
    with pytest.raises(ValueError, match=r"plant_deltas\['l'\].*shape \(3,\)"):
        jax.vmap(
            lambda x: make_scenario(
                CONVENTIONAL, theta_b0=x, plant_deltas={"l": jnp.array([0.1, 0.2, 0.3])}
            )
        )(jnp.zeros(4))
    with pytest.raises(ValueError, match=r"nominal\.m_b"):
        make_scenario(CONVENTIONAL, nominal=TABLE_2.replace(m_b=np.array([40.0, 50.0])))
    with pytest.raises(ValueError, match=r"theta_b0.*shape \(2,\)"):
        jax.jit(lambda x: make_scenario(CONVENTIONAL, theta_b0=x))(jnp.zeros(2))
    with pytest.raises(ValueError, match="actuators.tau_w_max"):
        make_scenario(CONVENTIONAL, actuators=Actuators(tau_w_max=np.array([1.0, 2.0])))
    with pytest.raises(ValueError, match="push"):
        jax.vmap(lambda f: make_scenario(CONVENTIONAL, push=Push(force=f, duration=jnp.ones(2))))(
            jnp.ones((4, 3))
        )
    # Pulses of one length are one scenario's pushes.
    make_scenario(CONVENTIONAL, push=Push(force=[1.0, 2.0], start=[0.0, 1.0], duration=0.1))


def test_a_scenario_built_by_hand_with_a_batch_inside_is_refused_by_simulate():
    scenario = make_scenario(CONVENTIONAL)
    batched_plant = dataclasses.replace(scenario, plant=TABLE_2.replace(m_b=np.ones(3)))
    with pytest.raises(ValueError, match=r"scenario\.plant\.m_b: one scenario takes a scalar"):
        simulate(CONVENTIONAL, HSMC, batched_plant, config=CONFIG)
    batched_state = dataclasses.replace(
        scenario,
        initial=dataclasses.replace(scenario.initial, q=jnp.zeros((4, 2)), dq=jnp.zeros((4, 2))),
    )
    with pytest.raises(ValueError, match=r"scenario\.initial\.q"):
        simulate(CONVENTIONAL, HSMC, batched_state, config=CONFIG)


def test_wrong_kinds_of_argument_get_a_message():
    scenario = make_scenario(CONVENTIONAL)
    with pytest.raises(ValueError, match=r"controller: expected a Controller.*get_controller"):
        simulate(CONVENTIONAL, None, scenario, config=CONFIG)
    with pytest.raises(ValueError, match=r"model: expected a Model.*the string 'conventional'"):
        simulate("conventional", HSMC, scenario, config=CONFIG)
    with pytest.raises(ValueError, match=r"model: expected a Model"):
        make_scenario("pendulum")
    with pytest.raises(ValueError, match=r"nominal: expected PhysicalParams.*got dict"):
        make_scenario(CONVENTIONAL, nominal={"m_b": 50.0})
    with pytest.raises(ValueError, match=r"scenario\.nominal: expected PhysicalParams"):
        bad = dataclasses.replace(scenario, nominal={"m_b": 50.0})
        simulate(CONVENTIONAL, HSMC, bad, config=CONFIG)


@pytest.mark.slow
def test_the_sweep_engines_lanes_flag_what_simulate_flags():
    """The early-exit engine finalizes its lanes itself: the same flag, the same voiding,
    and a valid lane beside an invalid one keeps its numbers. (Sweeps refuse such values
    up front; the engine's own inputs are traced, so it must not rely on that.)"""
    from jaxchair.studies.engine import Engine
    from jaxchair.studies.spec import SweepSpec

    spec = SweepSpec(
        controllers=("hsmc",), points={"delta_m_b": (0.0, 10.0, 0.0, 5.0)}, config=CONFIG
    )
    engine = Engine(spec, 4, jax.local_devices()[:1])
    assert engine.early_exit
    bad = engine.run("hsmc", {"delta_m_b": np.array([0.0, -100.0, 10.0, -48.0])})
    good = engine.run("hsmc", {"delta_m_b": np.array([0.0, 0.0, 10.0, 0.0])})
    np.testing.assert_array_equal(bad["invalid_input"], [False, True, False, True])
    assert_voided(bad, bad["invalid_input"])
    for name, value in bad.items():
        np.testing.assert_array_equal(value[[0, 2]], good[name][[0, 2]], err_msg=name)
