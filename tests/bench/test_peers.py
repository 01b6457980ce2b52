"""The bench's peers: the numba kernel and the diffrax rollout give `simulate`'s metrics on
chairs that balance and chairs that fall, under both controllers; where a peer is not
installed, the bench says "skipped" instead of failing."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import jaxchair as jc
from jaxchair.bench import format_table, run_bench
from jaxchair.bench._checks import FLOAT64_RTOL, compare_metrics
from jaxchair.bench._peers import PEERS, SKIP_NOTE

from . import _library

CONFIG = jc.SimConfig(T=5.0)
# θ_b0, Δm_b, ω_d. Under QSMC the first two balance (the second is Case 1) and the other
# three fall (at 0.248, 0.45 and 0.912 s); under HSMC the first two balance, the fourth
# falls (0.601 s) and the others neither fall nor settle within 5 s.
INPUTS = (
    np.array([0.05, 0.2, 1.3, 0.3, -0.25]),
    np.array([0.0, 0.0, 20.0, 60.0, 10.0]),
    np.array([10.0, 20.0, 10.0, 10.0, 10.0]),
)
OUTCOMES = {
    "qsmc": ([False, False, True, True, True], [True, True, False, False, False]),
    "hsmc": ([False, False, False, True, False], [True, True, False, False, False]),
}


@pytest.fixture(scope="module", params=["qsmc", "hsmc"])
def reference(request) -> tuple[str, dict[str, np.ndarray]]:
    controller = request.param
    metrics = _library.library_metrics(controller, INPUTS, CONFIG)
    fell, balanced = OUTCOMES[controller]
    assert metrics["fell"].tolist() == fell and metrics["balanced"].tolist() == balanced
    return controller, metrics


def _agrees(got: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> dict:
    """Every metric of `ref`, booleans equal, NaN patterns equal, the rest to the bench's
    float64 tolerance; measured on these runs the worst scaled error is ~1e-14."""
    assert set(got) == set(jc.sim.METRIC_NAMES)
    report = compare_metrics(got, ref, FLOAT64_RTOL)
    assert report["ok"], report["failures"]
    return report


# numba compiles its kernel on the first call (seconds, then cached on disk); diffrax
# compiles per controller and batch shape.
@pytest.mark.slow
@pytest.mark.parametrize("name", list(PEERS))
def test_peer_gives_the_library_metrics(reference, name):
    pytest.importorskip(name)
    controller, ref = reference
    run, workers = PEERS[name].load_runner()(*INPUTS, controller=controller, config=CONFIG)
    assert workers >= 1
    got = run(CONFIG.n_steps)
    _agrees(got, ref)
    np.testing.assert_array_equal(got["t_fall"], ref["t_fall"])  # the same step


@pytest.mark.slow
def test_the_numba_kernel_takes_its_horizon_at_run_time():
    pytest.importorskip("numba")
    from jaxchair.bench._numba import numba_runner

    run, _threads = numba_runner(*INPUTS, config=CONFIG)
    short = _library.library_metrics("qsmc", INPUTS, jc.SimConfig(T=0.3))
    _agrees(run(300), short)  # 300 steps = 0.3 s, from the same prepared inputs


def test_diffrax_rk4_is_the_classical_tableau():
    pytest.importorskip("diffrax")
    from jaxchair.bench._diffrax import classical_rk4

    tableau = type(classical_rk4()).tableau
    np.testing.assert_allclose(tableau.b_sol, [1 / 6, 1 / 3, 1 / 3, 1 / 6])
    np.testing.assert_allclose(tableau.c, [0.5, 0.5, 1.0])
    assert classical_rk4().order(None) == 4


@pytest.fixture
def peers_missing(monkeypatch):
    """numba and diffrax as if not installed: importing either raises ImportError."""
    for name in PEERS:
        monkeypatch.setitem(sys.modules, name, None)


@pytest.mark.slow
def test_a_missing_peer_is_reported_as_skipped(peers_missing):
    assert all(peer.version() is None for peer in PEERS.values())
    result = run_bench(quick=True, implementations=("numpy", *PEERS), grid=None, memory_sweep=None)
    assert result["machine"]["numba"] is None and result["machine"]["diffrax"] is None
    assert set(result["checks"]) == {"numpy/float64", "numpy/float32"}  # peers not checked
    rows = {r["impl"]: r for r in result["results"] if r["impl"] in PEERS}
    assert set(rows) == set(PEERS)
    for row in rows.values():
        assert row["status"] == "skipped" and row["note"] == SKIP_NOTE
        assert row["steps_per_s"] is None
    numpy64 = next(r for r in result["results"] if (r["impl"], r["dtype"]) == ("numpy", "float64"))
    assert numpy64["status"] == "ok" and numpy64["vs_numba"] is None
    table = format_table(result)
    for name in PEERS:
        assert f"{name}: skipped ({SKIP_NOTE})" in table
    numpy_line = next(line for line in table.splitlines() if line.startswith("numpy     float64"))
    assert numpy_line.count("skipped") == 2  # its vs numba and vs diffrax columns
