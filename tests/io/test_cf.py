"""The NetCDF files jaxchair writes are CF-1.10 and read back exactly as they were written.

A CF checker (`cf_checker.cf_report`, the IOOS compliance checker) runs on a small sweep's
`sweep.nc` (grid design, both controllers), a random design's, a boundary dataset and
`simulate --out run.nc` trajectories, and finds nothing; booleans stay booleans when read
back, and a trajectory's NetCDF values equal its `.npz` values bit for bit.
"""

from __future__ import annotations

import json

import netCDF4
import numpy as np
import pytest
import xarray as xr

import jaxchair as jc
from jaxchair.cli import main
from jaxchair.io._files import load_trajectory_npz
from jaxchair.sim._metrics import (
    METRIC_FLAG_MEANINGS,
    METRIC_LONG_NAMES,
    METRIC_NAMES,
    METRIC_UNITS,
)

from ..cf_checker import assert_cf_file

# The tests that compute a run or a sweep are `slow`; the names and the refusal before
# compute run in the quick loop.

T = 0.05
GRID = jc.SweepSpec(
    grid=(jc.GridAxis("theta_b0", -0.2, 0.2, 3), jc.GridAxis("delta_m_b", -10.0, 10.0, 3)),
    fixed={"omega_d": 10.0},
    config=jc.SimConfig(T=T),
)
RANDOM = jc.SweepSpec(
    random=(
        jc.RandomAxis("theta_b0", "uniform", -0.2, 0.2),
        jc.RandomAxis("delta_m_b", "lhs", -10.0, 10.0),
    ),
    samples=3,
    seed=1,
    config=jc.SimConfig(T=T),
)


def test_every_metric_has_units_or_flag_meanings_and_a_long_name():
    assert set(METRIC_LONG_NAMES) == set(METRIC_NAMES)
    assert set(METRIC_UNITS) | set(METRIC_FLAG_MEANINGS) == set(METRIC_NAMES)
    assert not set(METRIC_UNITS) & set(METRIC_FLAG_MEANINGS)
    assert all(METRIC_LONG_NAMES[name] != name for name in METRIC_NAMES)


@pytest.fixture(scope="module")
def grid_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("grid")
    return jc.run_sweep(GRID, out=out, progress=False), out / "sweep.nc"


@pytest.mark.slow
def test_grid_sweep_file_is_cf_and_reads_back_identical(grid_sweep):
    ds, path = grid_sweep
    assert_cf_file(path)
    back = jc.load_dataset(path)
    xr.testing.assert_identical(back, ds)
    for name in METRIC_FLAG_MEANINGS:
        assert back[name].dtype == bool, name
    assert list(back["controller"].values) == ["hsmc", "qsmc"]
    assert back.attrs["Conventions"] == "CF-1.10" and back.attrs["title"] == "jaxchair sweep"
    assert back.attrs["source"] == f"jaxchair {jc.__version__}"
    # In the file the controllers are CF labels; plain xarray reads them as a coordinate.
    with xr.open_dataset(path) as raw:
        assert raw["balanced"].dtype == bool
        assert list(raw["controller_name"].values) == ["hsmc", "qsmc"]
    with netCDF4.Dataset(path) as nc:
        assert nc["balanced"].dtype == np.int8
        assert nc["balanced"].flag_meanings == "not_balanced balanced"
        assert nc["peak_abs_tau_w"].units == "N m" and nc["energy_w"].units == "J"
        assert "_FillValue" in nc["t_fall"].ncattrs()  # NaN: the run never fell
        assert "_FillValue" not in nc["peak_abs_tau_w"].ncattrs()


@pytest.mark.slow
def test_plot_reads_a_cf_sweep_back(grid_sweep, tmp_path, capsys):
    _, path = grid_sweep
    assert main(["plot", str(path.parent), "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    assert (tmp_path / "stability_map.png").stat().st_size > 0


@pytest.mark.slow
def test_random_design_file_is_cf_and_reads_back_identical(tmp_path):
    ds = jc.run_sweep(RANDOM, out=tmp_path, progress=False)
    assert_cf_file(tmp_path / "sweep.nc")
    xr.testing.assert_identical(jc.load_dataset(tmp_path), ds)


@pytest.mark.slow
def test_boundary_file_is_cf_and_reads_back_identical(tmp_path):
    spec = jc.SweepSpec(
        grid=(jc.GridAxis("theta_b0", 0.0, 0.2, 2), jc.GridAxis("delta_m_b", -10.0, 10.0, 3)),
        fixed={"omega_d": 10.0},
        controllers=("hsmc",),
        config=jc.SimConfig(T=T),
    )
    ds = jc.find_boundary(spec, "delta_m_b", 5.0, progress=False)
    path = tmp_path / "boundary.nc"
    jc.save_dataset(ds, path)
    assert_cf_file(path)
    back = jc.load_dataset(path)
    xr.testing.assert_identical(back, ds)
    assert back["balanced_below"].dtype == bool and back["may_have_missed"].dtype == bool
    assert "find_boundary" in back.attrs["history"].splitlines()[-1]


@pytest.mark.slow
def test_an_old_file_without_labels_still_loads(grid_sweep, tmp_path):
    ds, _ = grid_sweep
    ds.to_netcdf(tmp_path / "old.nc")  # plain xarray: a string `controller` coordinate
    xr.testing.assert_identical(jc.load_dataset(tmp_path / "old.nc"), ds)


def _raw(path) -> dict[str, np.ndarray]:
    """Every variable of a NetCDF file as stored (no masking or scaling)."""
    with netCDF4.Dataset(path) as nc:
        nc.set_auto_maskandscale(False)
        return {name: np.asarray(var[...]) for name, var in nc.variables.items()}


def _same_bits(a: np.ndarray, b: np.ndarray, name: str) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape, (name, a.dtype, b.dtype, a.shape, b.shape)
    assert a.tobytes() == b.tobytes(), name


@pytest.mark.slow
@pytest.mark.parametrize(
    "argv",
    [
        ["--model", "pendulum", "--tau-w-max", "60", "--noise", "theta_b=0.001"],
        ["--model", "conventional", "--precision", "float32"],
    ],
    ids=["pendulum-realism", "conventional-float32"],
)
def test_simulate_nc_is_cf_and_equals_the_npz_bit_for_bit(tmp_path, capsys, argv):
    base = ["simulate", "--T", str(T), *argv]
    nc_path, npz_path, js = tmp_path / "run.nc", tmp_path / "run.npz", tmp_path / "run.json"
    assert main([*base, "--out", str(nc_path), "--json", str(js)]) == 0
    assert main([*base, "--out", str(npz_path)]) == 0
    capsys.readouterr()
    assert_cf_file(nc_path)

    nc = _raw(nc_path)
    npz = load_trajectory_npz(npz_path)
    _same_bits(nc["t"], npz["t"], "t")
    states = ("theta_b", "theta_w", "theta_p")[: npz["q"].shape[1]]
    inputs = ("w", "p")[: npz["tau"].shape[1]]
    pairs = {}
    for i, name in enumerate(states):
        pairs[name] = npz["q"][:, i]
        pairs[f"d{name}"] = npz["dq"][:, i]
        pairs[f"final_{name}"] = npz["q_final"][i]
        pairs[f"final_d{name}"] = npz["dq_final"][i]
        if "q_meas" in npz:
            pairs[f"{name}_measured"] = npz["q_meas"][:, i]
            pairs[f"d{name}_measured"] = npz["dq_meas"][:, i]
    for i, name in enumerate(inputs):
        pairs[f"tau_{name}"] = npz["tau"][:, i]
        pairs[f"power_{name}"] = npz["power"][:, i]
        if "tau_cmd" in npz:
            pairs[f"tau_cmd_{name}"] = npz["tau_cmd"][:, i]
    pairs["alive"] = npz["alive"].astype(np.int8)
    skip = {"t", "q", "dq", "tau", "power", "tau_cmd", "q_meas", "dq_meas", "alive"}
    skip |= {"q_final", "dq_final", "model", "controller"}
    for key in set(npz) - skip:  # the controller's diagnostics
        pairs[key] = npz[key]
    assert set(nc) == set(pairs) | {"t"}
    for name, expected in pairs.items():
        _same_bits(nc[name], np.array(expected, order="C"), name)

    with xr.open_dataset(nc_path) as ds:
        assert ds["alive"].dtype == bool and ds["t"].attrs["units"] == "s"
        assert ds.attrs["controller"] == str(npz["controller"])
        assert ds.attrs["model"] == str(npz["model"])
        assert json.loads(ds.attrs["run"]) == json.loads(js.read_text())


def test_simulate_refuses_other_suffixes_before_compute(tmp_path, capsys, monkeypatch):
    import jaxchair.cli as cli

    monkeypatch.setattr(cli._app, "computing", lambda *a, **k: pytest.fail("computed"))
    code = main(["simulate", "--T", str(T), "--out", str(tmp_path / "run.csv")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert ".npz" in err and ".nc" in err and "run.csv" in err
    assert not list(tmp_path.iterdir())
