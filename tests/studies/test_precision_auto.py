"""`precision = "auto"`: float32, then float64 for the untrusted scenarios; every verdict
that of the all-float64 sweep."""

import dataclasses

import numpy as np
import pytest

from jaxchair.bench._sweeps import grid_spec
from jaxchair.sim._metrics import METRIC_NAMES
from jaxchair.sim._realism import Realism
from jaxchair.studies._precision import untrusted
from jaxchair.studies.sweep import load_dataset, run_sweep

VERDICTS = ("fell", "diverged", "balanced", "pendulum_overrun")


def _compare(auto, full) -> None:
    for name in VERDICTS:
        assert np.array_equal(auto[name].values, full[name].values), name
    confirmed = auto["confirmed_float64"].values
    assert confirmed.any() and (~confirmed).any()
    # The confirmed scenarios carry float64's numbers (their noise keys kept), bitwise.
    for name in METRIC_NAMES:
        a, f = auto[name].values[confirmed], full[name].values[confirmed]
        assert np.array_equal(a, f, equal_nan=True), name


def test_auto_on_a_small_grid_with_noise(tmp_path):
    spec = dataclasses.replace(
        grid_spec((15, 5), 3.0, "auto"),
        controllers=("qsmc",),
        realism=Realism(noise_theta_b=0.002, tau_w_max=80.0),
    )
    auto = run_sweep(spec, out=tmp_path / "auto")
    full = run_sweep(dataclasses.replace(spec, precision="float64"))
    _compare(auto, full)
    assert auto["energy_w"].dtype == np.float64
    stored = load_dataset(tmp_path / "auto" / "sweep.nc")
    assert np.array_equal(stored["confirmed_float64"].values, auto["confirmed_float64"].values)


def test_untrusted_flags_near_thresholds_and_disagreeing_neighbours():
    spec = dataclasses.replace(
        grid_spec((3, 2), 1.0, "auto"), grid=grid_spec((3, 2), 1.0, "auto").grid[:1]
    )
    c = spec.config
    far = {
        "fell": np.zeros(3, bool),
        "diverged": np.zeros(3, bool),
        "balanced": np.ones(3, bool),
        "pendulum_overrun": np.zeros(3, bool),
        "max_abs_theta_b": np.full(3, 0.3 * c.theta_fall),
        "final_theta_b": np.full(3, 0.1 * c.balance_theta_b),
        "final_dtheta_b": np.full(3, 0.1 * c.balance_dtheta_b),
        "max_abs_theta_p": np.full(3, 0.2 * c.theta_p_max),
    }
    assert not untrusted(spec, far).any()
    for name, value in (
        ("max_abs_theta_b", 0.95 * c.theta_fall),
        ("final_theta_b", -1.05 * c.balance_theta_b),
        ("final_dtheta_b", 0.93 * c.balance_dtheta_b),
        ("max_abs_theta_p", 1.02 * c.theta_p_max),
    ):
        near = {k: v.copy() for k, v in far.items()}
        near[name][0] = value
        assert untrusted(spec, near).tolist() == [True, False, False], name
    odd = {k: v.copy() for k, v in far.items()}
    odd["balanced"][2] = False  # its neighbour (1) disagrees; 0 does not
    assert untrusted(spec, odd).tolist() == [False, True, True]


@pytest.mark.slow
def test_auto_is_verdict_equal_to_float64_on_the_stability_grid():
    """The issue's 121 x 71 grid at T = 20 s, both controllers (docs/sweeps.md)."""
    spec = grid_spec((121, 71), 20.0, "auto")
    _compare(run_sweep(spec), run_sweep(dataclasses.replace(spec, precision="float64")))


def test_float32_and_float64_runs_draw_the_same_noise():
    """The noise is drawn at float64 and rounded, so auto's two passes of a noisy scenario
    differ by precision, not by realisation."""
    import jax.numpy as jnp

    from jaxchair.physics._model import ChairState
    from jaxchair.sim._realism import Sensing, measure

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
