"""Pushes and the world beyond the paper in the closed loop (SPEC, "Beyond the paper").

- A pulse is on over [start, start + duration), at each RK4 stage's own time; pulses add.
- A nonzero pulse shorter than dt is refused (RK4 could miss it), naming the field.
- Sweep axes over slope and push equal single runs of the same scenario.
- Bad input on the command line: one line, exit 2 (hand-picked and property-based).
"""

from __future__ import annotations

import argparse

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxchair as jc
from jaxchair.cli import main
from jaxchair.cli._types import push_pulse
from jaxchair.sim import push_at


def test_pulse_is_on_over_its_half_open_interval_and_pulses_add():
    push = jc.Push(force=[10.0, -4.0], start=[1.0, 1.25], duration=[0.5, 1.0])
    t = jnp.array([0.999, 1.0, 1.2, 1.25, 1.499, 1.5, 2.249, 2.25])
    got = np.array([float(push_at(push, s)) for s in t])
    np.testing.assert_array_equal(got, [0, 10, 10, 6, 6, -4, -4, 0])


@pytest.mark.slow
def test_run_records_the_push_and_it_moves_the_chair():
    model = jc.get_model("pendulum")
    config = jc.SimConfig(T=2.0)
    push = jc.Push(force=80.0, start=0.5, duration=0.2)
    pushed = jc.simulate(model, jc.qsmc(), jc.make_scenario(model, push=push), config=config)
    calm = jc.simulate(model, jc.qsmc(), jc.make_scenario(model), config=config)
    t, force = np.asarray(pushed.trajectory["t"]), np.asarray(pushed.trajectory["push"])
    on = (t >= 0.5 - 1e-12) & (t < 0.7 - 1e-12)
    assert np.all(force[on] == 80.0) and np.all(force[~on] == 0.0)
    assert abs(on.sum() - 200) <= 1
    # Before the push the runs are the same, after it they are not.
    q_p, q_c = np.asarray(pushed.trajectory["q"]), np.asarray(calm.trajectory["q"])
    np.testing.assert_array_equal(q_p[t < 0.5], q_c[t < 0.5])
    assert np.max(np.abs(q_p[:, 0] - q_c[:, 0])) > 1e-2
    assert "push" not in calm.trajectory


@pytest.mark.slow
def test_a_pulse_shorter_than_a_step_is_refused():
    model = jc.get_model("pendulum")
    scenario = jc.make_scenario(model, push=jc.Push(force=50.0, start=1.0, duration=5e-4))
    with pytest.raises(ValueError, match="push_duration.*shorter than the step dt"):
        jc.simulate(model, jc.qsmc(), scenario, config=jc.SimConfig(T=1.0))
    # No force, no pulse: a zero duration is then fine.
    quiet = jc.make_scenario(model, push=jc.Push(force=0.0, start=1.0, duration=0.0))
    jc.simulate(model, jc.qsmc(), quiet, config=jc.SimConfig(T=0.01))


@pytest.mark.parametrize("field", ["start", "duration"])
def test_negative_push_times_refused(field):
    with pytest.raises(ValueError, match=f"Push.{field}"):
        jc.Push(**{field: -0.1})
    with pytest.raises(ValueError, match="realism: push_"):
        jc.Realism(**{f"push_{field}": -0.1})


def test_realism_pulses_round_trip_and_lengths_must_match():
    realism = jc.Realism(push_force=(100.0, -20.0), push_start=(1.0, 2.0), push_duration=0.2)
    assert jc.Realism.from_dict(realism.to_dict()) == realism
    assert realism.has_push
    with pytest.raises(ValueError, match="lengths"):
        jc.Realism(push_force=(1.0, 2.0), push_start=(1.0, 2.0, 3.0))


@pytest.mark.slow
def test_sweep_axes_over_slope_and_push_equal_single_runs():
    from jaxchair.studies.runner import run_scenario

    spec = jc.SweepSpec(
        controllers=("hsmc",),
        grid=(
            jc.GridAxis("slope", -0.03, 0.03, 2),
            jc.GridAxis("push_force", 0.0, 150.0, 2),
        ),
        fixed={"theta_b0": 0.05},
        config=jc.SimConfig(T=3.0),
        realism=jc.Realism(push_start=0.5, push_duration=0.3),
    )
    ds = jc.run_sweep(spec, progress=False)
    for i, slope in enumerate(ds["slope"].values):
        for j, force in enumerate(ds["push_force"].values):
            push = jc.Push(force=float(force), start=0.5, duration=0.3) if force else None
            single = run_scenario(
                controller="hsmc",
                theta_b0=0.05,
                omega_d=20.0,
                plant_deltas={"slope": float(slope)},
                config=spec.config,
                push=push,
                record=False,
            ).metrics
            cell = ds.isel(controller=0, slope=i, push_force=j)
            for name in ("fell", "balanced", "diverged"):
                assert bool(cell[name]) == bool(single[name]), (slope, force, name)
            for name in ("max_abs_theta_b", "energy_w", "final_theta_b"):
                np.testing.assert_allclose(float(cell[name]), single[name], rtol=1e-10)


BAD = [
    (["simulate", "--push", "100:1"], "FORCE:START:DURATION"),
    (["simulate", "--push", "100:1:x"], "not a number"),
    (["simulate", "--push", "100:-1:0.2"], "START must be >= 0"),
    (["simulate", "--push", "100:1:-0.2"], "DURATION must be >= 0"),
    (["simulate", "--push", "100:1:0.0001"], "shorter than the step dt"),
    (["simulate", "--plant", "slope=nan"], "finite"),
    (["simulate", "--plant", "slope=1.6"], "PhysicalParams.slope"),
    (["simulate", "--param", "lean=-2"], "PhysicalParams.lean"),
    (["sweep", "--plant", "slope=-2:2:3", "--T", "1"], "slope"),
    (["sweep", "--push-duration", "-1", "--theta-b0", "0:0.1:2"], "--push-duration"),
]


@pytest.mark.cli
@pytest.mark.parametrize(("argv", "needle"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_world_input_exits_2_with_one_line(capsys, tmp_path, argv, needle):
    if argv[0] == "sweep":
        argv = [*argv, "--out", str(tmp_path / "s")]
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err


@settings(max_examples=200, deadline=None)
@given(st.text(alphabet="0123456789.:-+eEinfa ", max_size=20))
def test_push_flag_parses_three_numbers_or_names_the_problem(text):
    try:
        force, start, duration = push_pulse(text)
    except argparse.ArgumentTypeError as exc:
        assert str(exc)  # a message, never another exception
        return
    assert all(np.isfinite([force, start, duration]))
    assert start >= 0 and duration >= 0
