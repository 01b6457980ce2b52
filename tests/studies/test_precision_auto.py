"""`precision = "auto"`: float32, then float64 for the untrusted scenarios; every verdict
that of the all-float64 sweep."""

import dataclasses
import functools
import math

import jax
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxchair.bench._sweeps import grid_spec
from jaxchair.sim import Realism
from jaxchair.sim._config import SimConfig
from jaxchair.sim._metrics import METRIC_NAMES, verdict_margins
from jaxchair.studies._precision import MARGIN, confirm, untrusted
from jaxchair.studies.engine import INDEX, Engine
from jaxchair.studies.spec import GridAxis, RandomAxis, SweepSpec
from jaxchair.studies.sweep import load_dataset, run_sweep, sample_points

VERDICTS = ("fell", "diverged", "balanced", "tracking", "pendulum_overrun")


def _verdicts(ds) -> dict[str, np.ndarray]:
    """Every verdict of a dataset or a metrics dict; the torque limit's is its margin's
    sign (never exceeded a limit: >= 0)."""
    values = {name: np.asarray(ds[name]) for name in (*VERDICTS, "margin_torque")}
    return {**{v: values[v] for v in VERDICTS}, "torque": values["margin_torque"] >= 0}


def _compare(auto, full) -> None:
    va, vf = _verdicts(auto), _verdicts(full)
    for name in va:
        assert np.array_equal(va[name], vf[name]), name
    confirmed = auto["confirmed_float64"].values
    assert confirmed.any() and (~confirmed).any()
    # The confirmed scenarios carry float64's numbers (their noise keys kept), bitwise.
    for name in METRIC_NAMES:
        a, f = auto[name].values[confirmed], full[name].values[confirmed]
        assert np.array_equal(a, f, equal_nan=True), name


# -- the rule, on numbers -----------------------------------------------------------------

CONFIG = SimConfig(T=1.0)
ONE = SweepSpec(
    controllers=("hsmc",),
    random=(RandomAxis("theta_b0", "uniform", -0.1, 0.1),),
    samples=1,
    config=CONFIG,
    precision="auto",
)


def _judged(raw: dict[str, np.ndarray], omega_d, peak_ratio) -> dict[str, np.ndarray]:
    """A run's metrics from its accumulated numbers, judged as the simulator judges."""
    c = CONFIG
    omega_d, peak_ratio = np.atleast_1d(omega_d), np.atleast_1d(peak_ratio)
    fell = raw["diverged"] | (raw["max_abs_theta_b"] >= c.theta_fall)
    judged = verdict_margins(
        fell,
        raw["diverged"],
        raw["max_abs_theta_b"],
        raw["max_abs_theta_p"],
        raw["final_theta_b"],
        raw["final_dtheta_b"],
        raw["final_speed_error"],
        omega_d,
        peak_ratio,
        c,
        xp=np,
    )
    overrun = raw["max_abs_theta_p"] > c.theta_p_max
    return {
        **raw,
        **judged,
        "fell": fell,
        "pendulum_overrun": overrun,
        "invalid_input": np.zeros_like(fell),
    }


def _raw(**kw) -> dict[str, np.ndarray]:
    """One upright run far from every threshold, with `kw`'s numbers instead."""
    c = CONFIG
    raw = {
        "diverged": False,
        "max_abs_theta_b": 0.3 * c.theta_fall,
        "max_abs_theta_p": 0.2 * c.theta_p_max,
        "final_theta_b": 0.1 * c.balance_theta_b,
        "final_dtheta_b": -0.1 * c.balance_dtheta_b,
        "final_speed_error": 0.1,
    }
    raw.update(kw)
    return {k: np.atleast_1d(np.asarray(v)) for k, v in raw.items()}


def test_untrusted_flags_every_fall_whatever_it_overshot():
    """The issue's sample 1935: float32 fell with |θ_b| 1.2 θ_fall at its fall step, where
    float64 peaks at 0.978 θ_fall. A fall's overshoot says nothing of float64: flagged."""
    c = CONFIG
    far = _judged(_raw(), 10.0, 0.5)
    assert not untrusted(ONE, far).any()
    for raw in (
        _raw(max_abs_theta_b=1.201 * c.theta_fall),
        _raw(max_abs_theta_b=4.6 * c.theta_fall),
        _raw(diverged=True),
    ):
        assert untrusted(ONE, _judged(raw, 10.0, 0.5)).all()
    # An invalid input has no verdict (`void_invalid`): booleans false, numbers NaN.
    invalid = {
        k: np.zeros(1, bool) if v.dtype == bool else np.full(1, np.nan) for k, v in far.items()
    }
    invalid["invalid_input"][:] = True
    assert untrusted(ONE, invalid).all()


def test_untrusted_flags_each_verdict_near_its_threshold():
    c = CONFIG
    omega_d = 10.0
    band = 0.1 * abs(omega_d) + 0.5
    for name, raw, peak in (
        ("fall", _raw(max_abs_theta_b=0.95 * c.theta_fall), 0.5),
        ("balance pitch", _raw(final_theta_b=-1.05 * c.balance_theta_b), 0.5),
        ("balance rate", _raw(final_dtheta_b=0.93 * c.balance_dtheta_b), 0.5),
        ("pendulum", _raw(max_abs_theta_p=1.02 * c.theta_p_max), 0.5),
        ("tracking, inside", _raw(final_speed_error=-0.95 * band), 0.5),
        ("tracking, outside", _raw(final_speed_error=1.08 * band), 0.5),
        ("torque, below", _raw(), 0.95),
        ("torque, over", _raw(), 1.04),
    ):
        assert untrusted(ONE, _judged(raw, omega_d, peak)).all(), name
    # Far outside a band is as decided as far inside: not flagged.
    for raw, peak in ((_raw(final_speed_error=3 * band), 0.5), (_raw(), 3.0)):
        assert not untrusted(ONE, _judged(raw, omega_d, peak)).any()
    # A run that did not settle is re-run however far from a threshold: its pendulum spun
    # round, or it still rocks at the end.
    for raw in (
        _raw(max_abs_theta_p=30.0 * c.theta_p_max),
        _raw(final_dtheta_b=20.0 * c.balance_dtheta_b),
    ):
        assert untrusted(ONE, _judged(raw, omega_d, 0.5)).all()


_unit = st.floats(-1.0, 1.0)


@given(
    st.floats(0.0, 1.6) | st.floats(1.1, 4.6),  # max |θ_b| / θ_fall (> 1: a fall step)
    st.floats(0.0, 2.0),  # max |θ_p| / θ_p_max
    st.floats(-3.0, 3.0),  # final θ_b / band
    st.floats(-3.0, 3.0),  # final θ̇_b / band
    st.floats(-3.0, 3.0),  # final speed error / speed band
    st.floats(-25.0, 25.0),  # ω_d
    st.floats(0.0, 2.0),  # peak |τ_cmd| / τ_max
    st.tuples(_unit, _unit, _unit, _unit, _unit, _unit),
    st.floats(0.0, 1.6),  # float64's max |θ_b| / θ_fall where float32 fell
)
def test_a_parting_smaller_than_the_margin_flips_only_flagged_verdicts(
    theta_b, theta_p, final_b, final_db, speed, omega_d, torque, part, fell_peak
):
    """float64's numbers differ from float32's by less than `MARGIN` of each threshold
    (where float32 ran to the end), or anyhow (where it fell): every verdict that differs
    is flagged."""
    c = CONFIG
    band = 0.1 * abs(omega_d) + 0.5
    scale = (c.theta_fall, c.theta_p_max, c.balance_theta_b, c.balance_dtheta_b, band, 1.0)
    base = (theta_b, theta_p, final_b, final_db, speed, torque)
    f32 = [b * s for b, s in zip(base, scale, strict=True)]
    f64 = [(b + 0.999 * MARGIN * d) * s for b, d, s in zip(base, part, scale, strict=True)]
    if theta_b >= 1.0:  # a fall ends the run: float64 may have gone anywhere
        f64[0] = fell_peak * c.theta_fall
    names = ("max_abs_theta_b", "max_abs_theta_p", "final_theta_b", "final_dtheta_b")

    def judged(v):
        raw = _raw(**dict(zip(names, (abs(v[0]), abs(v[1]), v[2], v[3]), strict=True)))
        raw["final_speed_error"] = np.atleast_1d(v[4])
        return _judged(raw, omega_d, max(v[5], 0.0))

    a, b = judged(f32), judged(f64)
    differ = any(
        bool(a[v][0] != b[v][0]) for v in ("fell", "balanced", "tracking", "pendulum_overrun")
    ) or bool((a["margin_torque"][0] >= 0) != (b["margin_torque"][0] >= 0))
    if differ:
        assert untrusted(ONE, a)[0]


def test_untrusted_flags_disagreeing_grid_neighbours():
    spec = dataclasses.replace(
        grid_spec((3, 2), 1.0, "auto"), grid=grid_spec((3, 2), 1.0, "auto").grid[:1]
    )
    far = _judged(_raw(), 10.0, 0.5)
    odd = {k: np.repeat(v, 3) for k, v in far.items()}
    assert not untrusted(spec, odd).any()
    odd["tracking"][2] = False  # its neighbour (1) disagrees; 0 does not
    assert untrusted(spec, odd).tolist() == [False, True, True]


# -- the rule, on sweeps ------------------------------------------------------------------

REALISM = {  # torque limit, motor lag, noise (and the delay of `_random_spec`)
    "mild": Realism(tau_w_max=70.0, motor_lag=0.005, noise_theta_b=0.002, noise_dtheta_w=0.05),
    "harsh": Realism(tau_w_max=60.0, motor_lag=0.02, noise_theta_b=0.002, noise_dtheta_w=0.05),
}


def _random_spec(controllers, seed: int, samples: int, T: float, realism: str) -> SweepSpec:
    """A random design with every realism option on (torque limit, motor lag, noise, a
    one-period measurement delay), tilts wide enough to give falls early, late and none."""
    return SweepSpec(
        controllers=controllers,
        random=(
            RandomAxis("theta_b0", "uniform", -0.6, 0.6),
            RandomAxis("delta_m_b", "uniform", -30.0, 40.0),
            RandomAxis("omega_d", "uniform", 0.0, 20.0),
        ),
        samples=samples,
        seed=seed,
        config=SimConfig(T=T, delay_periods=1),
        realism=REALISM[realism],
        precision="auto",
    )


@functools.cache
def _engine(precision: str, samples: int, T: float, realism: str) -> Engine:
    """The random designs' compiled programs, one per controller, precision and horizon,
    shared by every spec and test here (the specs differ in their seeds, so in their points
    only)."""
    spec = _random_spec(("hsmc",), 0, samples, T, realism)  # each controller compiles on use
    return Engine(dataclasses.replace(spec, precision=precision), samples, jax.devices()[:1])


def _auto_against_float64(specs: list[SweepSpec], realism: str) -> tuple[int, int]:
    """`confirm` on each spec's float32 metrics against its all-float64 metrics: every
    verdict equal and every re-run bitwise float64's; float32 alone's flips and the
    re-runs, over all."""
    n, T = specs[0].samples, specs[0].config.T
    engines = {p: _engine(p, n, T, realism) for p in ("float32", "float64")}
    flips = reruns = 0
    for spec in specs:
        points = sample_points(spec)
        for c in spec.controllers:
            f32 = engines["float32"].run(c, points)
            f64 = engines["float64"].run(c, points)

            def run(controller, chosen, index):
                return engines["float64"].run(controller, {**chosen, INDEX: index})

            auto = {k: v.copy() for k, v in f32.items()}
            done = confirm(spec, points, {c: auto}, run)[c]
            v32, vauto, v64 = (_verdicts(m) for m in (f32, auto, f64))
            for name in v64:
                assert np.array_equal(vauto[name], v64[name]), (spec.seed, c, name)
                flips += int((v32[name] != v64[name]).sum())
            for name in METRIC_NAMES:
                assert np.array_equal(auto[name][done], f64[name][done], equal_nan=True), name
            reruns += int(done.sum())
    return flips, reruns


@pytest.mark.slow
def test_auto_on_a_random_design_with_realism(tmp_path):
    """The whole sweep (HSMC, realism on, T = 3 s) against all-float64: falls, unsettled
    runs and near-misses re-run, settled runs kept; the dataset stores which."""
    spec = _random_spec(("hsmc",), 0, 150, 3.0, "mild")
    auto = run_sweep(spec, out=tmp_path / "auto", progress=False)
    full = run_sweep(dataclasses.replace(spec, precision="float64"), progress=False)
    _compare(auto, full)
    assert auto["energy_w"].dtype == np.float64
    stored = load_dataset(tmp_path / "auto" / "sweep.nc")
    assert np.array_equal(stored["confirmed_float64"].values, auto["confirmed_float64"].values)


@pytest.mark.slow
def test_auto_is_verdict_equal_to_float64_on_random_designs():
    """Harsh realism over the full horizon, HSMC and QSMC on three seeds, LQR on one: float32
    alone gets some verdicts wrong (QSMC chairs whose pendulum spins round), `auto` none."""
    specs = [_random_spec(("hsmc", "qsmc"), s, 80, 20.0, "harsh") for s in (0, 1, 2)]
    specs.append(_random_spec(("lqr_pm",), 0, 80, 20.0, "harsh"))
    flips, _ = _auto_against_float64(specs, "harsh")
    assert flips > 0


@pytest.mark.slow
def test_auto_repairs_the_issues_sample_1935():
    """Issue 23's sample 1935 (HSMC, ω_d = 10 rad/s, T = 20 s) on its own: float64 peaks at
    0.978 θ_fall and stays up, float32 falls late (in the issue's 2000-sample sweep its
    fall step overshot θ_fall by 20 %, here by less: another lane layout, other bits);
    `auto` re-runs the fall and says what float64 says."""
    spec = SweepSpec(
        controllers=("hsmc",),
        points={"theta_b0": (0.44354811912022074,), "delta_m_b": (18.322937494064945,)},
        fixed={"omega_d": 10.0},
        config=SimConfig(T=20.0),
        precision="auto",
    )
    f32 = run_sweep(dataclasses.replace(spec, precision="float32"), progress=False)
    f64 = run_sweep(dataclasses.replace(spec, precision="float64"), progress=False)
    auto = run_sweep(spec, progress=False)
    assert bool(f32["fell"].item()) and not bool(f64["fell"].item())
    assert f64["max_abs_theta_b"].item() == pytest.approx(0.978 * math.pi / 2, abs=1e-3)
    assert not bool(auto["fell"].item()) and bool(auto["confirmed_float64"].item())


@pytest.mark.slow
def test_auto_is_verdict_equal_to_float64_on_the_stability_grid():
    """Points of the issue's 121 x 71 grid at T = 20 s, both controllers (docs/sweeps.md):
    every fourth θ_b0 (steps of 0.04 rad) and every other Δm_b (odd kg, steps of 2 kg), so
    1085 of its 8591 points, among them four of the whole grid's 16 float32 flips (HSMC
    falls at Δm_b = 19 kg). float32 alone flips some verdicts, `auto` none."""
    spec = grid_spec((121, 71), 20.0, "auto")
    spec = dataclasses.replace(
        spec, grid=(GridAxis("theta_b0", -0.6, 0.6, 31), GridAxis("delta_m_b", -29.0, 39.0, 35))
    )
    full = run_sweep(dataclasses.replace(spec, precision="float64"))
    _compare(run_sweep(spec), full)
    v32 = _verdicts(run_sweep(dataclasses.replace(spec, precision="float32")))
    vf = _verdicts(full)
    assert sum(int((v32[name] != vf[name]).sum()) for name in vf) > 0


def test_float32_and_float64_runs_draw_the_same_noise():
    """The noise is drawn at float64 and rounded, so auto's two passes of a noisy scenario
    differ by precision, not by realisation."""
    import jax.numpy as jnp

    from jaxchair.physics._model import ChairState
    from jaxchair.sim import Sensing
    from jaxchair.sim._paths import measure

    sensing = Sensing(noise_theta_b=0.01, noise_dtheta_w=0.1, key=7)
    reads = []
    for dtype in (jnp.float64, jnp.float32):
        state = ChairState(q=jnp.zeros(3, dtype), dq=jnp.zeros(3, dtype))
        reads.append(np.asarray(measure(state, sensing, jnp.int32(11)).q, np.float64))
    assert reads[0][0] != 0
    np.testing.assert_allclose(reads[1], reads[0], rtol=1e-6)


def test_auto_refuses_several_processes(tmp_path):
    spec = grid_spec((3, 2), 0.1, "auto")
    with pytest.raises(ValueError, match="confirms on one process"):
        run_sweep(spec, out=tmp_path / "s", process_count=2, process_index=0)
