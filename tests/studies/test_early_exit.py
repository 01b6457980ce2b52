"""Early exit with lane refill (`jaxchair.studies._lanes`): retiring decided scenarios and
refilling their lanes changes no scenario's numbers, with realism options and noise on."""

import dataclasses

import jax
import numpy as np
import pytest

from jaxchair.sim import Realism
from jaxchair.sim._config import SimConfig
from jaxchair.sim._metrics import METRIC_NAMES
from jaxchair.studies._lanes import LaneQueue, segment_steps
from jaxchair.studies.engine import Engine
from jaxchair.studies.spec import GridAxis, SweepSpec
from jaxchair.studies.sweep import run_sweep, sample_points

VERDICTS = ("fell", "diverged", "balanced", "pendulum_overrun")
T = 1.5  # 1500 steps: falls early (large tilts), late (near the edge) and never


PAPER = Realism()


def _spec(controller: str, realism: Realism = PAPER, **kw) -> SweepSpec:
    return SweepSpec(
        controllers=(controller,),
        grid=(GridAxis("theta_b0", -0.45, 0.45, 13), GridAxis("delta_m_b", 0.0, 40.0, 3)),
        fixed={"omega_d": 10.0},
        config=SimConfig(T=T),
        realism=realism,
        **kw,
    )


REALISM = Realism(noise_theta_b=0.004, noise_dtheta_w=0.02, tau_w_max=60.0, motor_lag=0.004)


def _equal(a: dict, b: dict, names=METRIC_NAMES) -> list[str]:
    return [m for m in names if not np.array_equal(a[m], b[m], equal_nan=True)]


@pytest.mark.slow
@pytest.mark.parametrize(
    "controller, realism",
    [("qsmc", REALISM), ("hsmc", REALISM), ("qsmc", Realism()), ("lqr_cm", Realism())],
)
def test_refill_changes_no_bits(controller, realism):
    """Few lanes and short segments (every lane refilled many times, scenarios started
    out of order, noise keys following them) against the same compiled lanes run once over
    the whole horizon with a lane per scenario: every metric bitwise equal."""
    spec = _spec(controller, realism)
    points = sample_points(spec)
    n, steps = spec.n_points, spec.config.n_steps
    refilled = Engine(spec, n, jax.devices()[:1], lanes=8, segment=50)
    one_pass = Engine(spec, n, jax.devices()[:1], lanes=n, segment=steps)
    a, b = refilled.run(controller, points), one_pass.run(controller, points)
    assert _equal(a, b) == []
    # The grid has early, late and no falls, and the lanes really were refilled.
    t_fall = a["t_fall"][a["fell"]]
    if controller != "lqr_cm":
        assert t_fall.min() < 0.3 * T and t_fall.max() > 0.3 * T and (~a["fell"]).any()
    assert refilled.lane_steps < one_pass.lane_steps or not a["fell"].any()


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["qsmc", "hsmc"])
def test_early_exit_agrees_with_the_full_horizon_engine(controller):
    """Against the engine before early exit (`stop_at="horizon"`: one shared clock, so XLA
    contracts other multiply-adds into FMAs): the same verdicts and fall times, and every
    float metric of QSMC's smooth loop to 1e-9 relative. HSMC's sign() switching turns a
    last-bit difference into another chattering sequence, so its torque peaks only agree
    to 1e-3 relative (measured: docs/sweeps.md, "Early exit")."""
    spec = _spec(controller, REALISM)
    points = sample_points(spec)
    early = Engine(spec, spec.n_points, jax.devices()[:1]).run(controller, points)
    full_spec = dataclasses.replace(spec, stop_at="horizon")
    full = Engine(full_spec, spec.n_points, jax.devices()[:1]).run(controller, points)
    assert _equal(early, full, VERDICTS) == []
    assert early["fell"].any() and (~early["fell"]).any()
    np.testing.assert_allclose(early["t_fall"], full["t_fall"], rtol=0, atol=1.5e-3)
    rtol = 1e-9 if controller == "qsmc" else 1e-3
    for name in METRIC_NAMES:
        if name not in VERDICTS and name != "t_fall":
            np.testing.assert_allclose(early[name], full[name], rtol=rtol, atol=1e-9, err_msg=name)


@pytest.mark.slow
def test_overrun_stops_with_its_numbers_up_to_the_overrun():
    """`stop_at="overrun"`: the same `balanced` and `pendulum_overrun` as running on (an
    overrun run is not balanced, whatever follows); scenarios that never overran are
    bitwise those of `stop_at="fall"`; an overrun one's numbers are those up to the
    overrun, so at most the full run's peaks and energies."""
    spec = _spec("qsmc", Realism(), stop_at="overrun")
    spec = dataclasses.replace(spec, config=SimConfig(T=T, theta_p_max=0.35))
    points = sample_points(spec)
    engine = Engine(spec, spec.n_points, jax.devices()[:1], lanes=8, segment=50)
    stopped = engine.run("qsmc", points)
    fall = Engine(dataclasses.replace(spec, stop_at="fall"), spec.n_points, jax.devices()[:1])
    full = fall.run("qsmc", points)
    over = full["pendulum_overrun"]
    assert over.any() and (~over).any()
    assert _equal(stopped, full, ("balanced", "pendulum_overrun")) == []
    calm = {m: v[~over] for m, v in stopped.items()}
    assert _equal(calm, {m: v[~over] for m, v in full.items()}) == []
    for name in ("energy_w", "energy_p", "peak_abs_tau_w", "max_abs_theta_p"):
        assert np.all(stopped[name][over] <= full[name][over])
    # Held at the overrun: the numbers do not depend on where segments end.
    other = Engine(spec, spec.n_points, jax.devices()[:1], lanes=4, segment=300)
    assert _equal(other.run("qsmc", points), stopped) == []


@pytest.mark.slow
def test_jobs_in_any_order_give_the_same_chunks():
    """A sweep's chunks streamed through the lanes in another order (other neighbours in
    every segment): each chunk's metrics bitwise the same, noise keys included."""
    spec = _spec("qsmc", REALISM)
    points = sample_points(spec)
    bounds = [(0, 10), (10, 25), (25, 39)]

    def jobs(order):
        return [
            (i, {k: v[bounds[i][0] : bounds[i][1]] for k, v in points.items()}, bounds[i][0])
            for i in order
        ]

    engine = Engine(spec, 16, jax.devices()[:1], lanes=4, segment=100)
    forward = {k: m for k, m, _ in engine.stream("qsmc", jobs([0, 1, 2]))}
    backward = {k: m for k, m, _ in engine.stream("qsmc", jobs([2, 0, 1]))}
    assert sorted(forward) == [0, 1, 2]
    for i in range(3):
        assert _equal(forward[i], backward[i]) == []


@pytest.mark.slow
def test_sweep_defaults_to_early_exit_and_resumes_identically(tmp_path):
    """`run_sweep` retires fallen scenarios by default (fewer steps than the horizon),
    with the full-horizon verdicts; a run resumed from a folder missing a chunk gives the
    same dataset."""
    spec = _spec("qsmc", REALISM, chunk_size=10)
    ds = run_sweep(spec, out=tmp_path / "a")
    full = run_sweep(dataclasses.replace(spec, stop_at="horizon"))
    assert ds.attrs["stop_at"] == "fall"
    assert ds.attrs["lane_steps_last_session"] < spec.n_points * spec.config.n_steps
    for name in VERDICTS:
        assert np.array_equal(ds[name].values, full[name].values)
    chunk = sorted((tmp_path / "a" / "chunks").iterdir())[1]
    chunk.unlink()
    resumed = run_sweep(spec, out=tmp_path / "a", resume=True)
    for name in METRIC_NAMES:
        assert np.array_equal(resumed[name].values, ds[name].values, equal_nan=True), name


def test_lane_queue_feeds_across_jobs_and_completes_them():
    queue = LaneQueue(
        iter([("a", {"x": np.arange(3.0)}, 0), ("b", {"x": np.arange(10.0, 12.0)}, 3)]),
        index="i",
    )
    owner, where, cols = queue.take(4)
    assert owner.tolist() == [0, 0, 0, 1] and where.tolist() == [0, 1, 2, 0]
    assert cols["x"].tolist() == [0.0, 1.0, 2.0, 10.0] and cols["i"].tolist() == [0, 1, 2, 3]
    done = queue.record(owner[:3], where[:3], {"m": np.array([5.0, 6.0, 7.0])})
    assert [j.key for j in done] == ["a"] and done[0].metrics["m"].tolist() == [5.0, 6.0, 7.0]
    owner, where, cols = queue.take(4)
    assert owner.tolist() == [1] and cols["i"].tolist() == [4]
    assert queue.take(4)[0].size == 0


def test_segment_steps_divides_the_horizon_where_it_can():
    assert segment_steps(20000) == 1000
    assert segment_steps(300) == 300
    assert 20011 % segment_steps(20011) != 0  # a prime: lanes past T are held still
    assert segment_steps(1500, 1000) == 750


@pytest.mark.slow
def test_inputs_of_any_numeric_kind_are_cast_by_name():
    """Integer axis values and a float or unsigned scenario index (read back from a
    dataset, say) are cast to what the compiled lanes take, as the full-horizon path does."""
    spec = _spec("qsmc", REALISM)
    engine = Engine(spec, 8, jax.devices()[:1], lanes=4, segment=100)
    as_float = engine.run(
        "qsmc",
        {
            "theta_b0": np.array([0.0, 1.0]) * 0,
            "delta_m_b": np.array([0.0, 10.0]),
            "scenario_index": np.array([3.0, 5.0]),
        },
    )
    as_int = engine.run(
        "qsmc",
        {
            "theta_b0": np.array([0, 0]),
            "delta_m_b": np.array([0, 10]),
            "scenario_index": np.array([3, 5], np.uint32),
        },
    )
    assert _equal(as_float, as_int) == []
    with pytest.raises(ValueError, match="lanes must be a positive multiple"):
        Engine(spec, 8, jax.devices()[:1], lanes=0).lanes_of("qsmc")
