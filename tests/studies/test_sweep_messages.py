"""What a sweep says when it refuses, and what it runs where the docs promise it runs:
swept values out of range name the first bad scenario, a `[realism]` push of several
pulses runs on any grid, a resume with other settings names the field, and a full disk
at the end keeps the finished chunks and says ENOSPC."""

from __future__ import annotations

import errno
import json

import numpy as np
import pytest
import xarray as xr
from hypothesis import given
from hypothesis import strategies as st

import jaxchair as jc
from jaxchair._validate import InputError
from jaxchair.cli import main
from jaxchair.io import _space
from jaxchair.physics import TABLE_2
from jaxchair.studies.runner import run_scenario
from jaxchair.studies.sweep import (
    SweepFolderError,
    load_dataset,
    prepare_folder,
    prepare_folder_check,
    sample_points,
    spec_difference,
    validate_points,
)

SHORT = jc.SimConfig(T=0.1)
PULSES = {"push_force": (50.0, -50.0), "push_start": (0.01, 0.05), "push_duration": (0.02, 0.02)}


def _first_bad_mass(spec: jc.SweepSpec, points: dict) -> None:
    """`validate_points` refuses iff a scenario's body mass is <= 0, naming the first."""
    bad = np.flatnonzero(TABLE_2.m_b + points["delta_m_b"] <= 0)
    if bad.size == 0:
        validate_points(spec, points)
        return
    with pytest.raises(InputError) as refused:
        validate_points(spec, points)
    text, first = str(refused.value), int(bad[0])
    value = float(points["delta_m_b"][first])
    assert f"scenario {first} of {spec.n_points} (delta_m_b = {value!r})" in text, text
    assert f"m_b: must be > 0, got {TABLE_2.m_b + value!r}" in text, text
    assert "array(" not in text and len(text) < 300


def test_a_normal_axis_drawing_one_negative_mass_names_it():
    """The hostile case: 400 normal draws, one mass below zero; all 400 were printed."""
    spec = jc.SweepSpec(
        controllers=("hsmc",),
        random=(jc.RandomAxis("delta_m_b", "normal", 0.0, 40.0),),
        samples=400,
        config=SHORT,
    )
    points = sample_points(spec)
    assert (TABLE_2.m_b + points["delta_m_b"] <= 0).any()
    _first_bad_mass(spec, points)


@given(
    st.lists(
        st.floats(-200.0, 200.0, allow_subnormal=False) | st.sampled_from([-48.0, -47.999]),
        min_size=1,
        max_size=300,
    )
)
def test_any_design_with_a_negative_mass_names_the_first(values):
    spec = jc.SweepSpec(controllers=("hsmc",), points={"delta_m_b": values}, config=SHORT)
    _first_bad_mass(spec, {"delta_m_b": np.asarray(values, dtype=float)})


def test_a_bad_gain_on_a_grid_names_the_grid_values():
    spec = jc.SweepSpec(
        controllers=("qsmc",),
        grid=(jc.GridAxis("theta_b0", 0.0, 0.2, 3), jc.GridAxis("rho1", -1.0, 1.0, 5)),
        config=SHORT,
    )
    with pytest.raises(InputError, match=r"scenario 0 of 15 \(theta_b0 = 0\.0, rho1 = -1\.0\)"):
        validate_points(spec, sample_points(spec))


@pytest.mark.parametrize("n", [1, 2, 5, 7])
def test_several_pulses_are_checked_on_any_grid(n):
    """A 5-point grid with two pulses was refused with NumPy's broadcast message."""
    realism = jc.Realism.from_dict(PULSES)
    spec = jc.SweepSpec(
        controllers=("hsmc",),
        grid=(jc.GridAxis("theta_b0", 0.0, 0.2, n) if n > 1 else jc.GridAxis("theta_b0", 0, 0, 1),),
        realism=realism,
        config=SHORT,
    )
    validate_points(spec, sample_points(spec))
    # A swept push field sets it for every pulse: too short a duration names its scenario.
    spec = jc.SweepSpec(
        controllers=("hsmc",),
        grid=(jc.GridAxis("push_duration", 0.0, 0.04, 5),),
        realism=jc.Realism.from_dict({k: v for k, v in PULSES.items() if k != "push_duration"}),
        config=SHORT,
    )
    with pytest.raises(InputError, match=r"scenario 0 of 5 \(push_duration = 0\.0\).*shorter"):
        validate_points(spec, sample_points(spec))


def test_a_resume_with_other_settings_names_the_fields(tmp_path):
    spec = jc.SweepSpec(
        controllers=("qsmc",), grid=(jc.GridAxis("theta_b0", 0, 0.1, 6),), chunk_size=2
    )
    prepare_folder(tmp_path, spec, 2, resume=False, overwrite=False)
    for other, needle in (
        (
            jc.SweepSpec(controllers=("qsmc",), grid=spec.grid, chunk_size=3),
            "chunk_size: 2 in the folder, 3 here",
        ),
        (
            jc.SweepSpec(controllers=("qsmc",), grid=spec.grid),
            "chunk_size: 2 in the folder, not set here",
        ),
        (
            jc.SweepSpec(
                controllers=("qsmc",), grid=spec.grid, chunk_size=2, config=jc.SimConfig(T=2.0)
            ),
            "config.T: ",
        ),
    ):
        with pytest.raises(SweepFolderError, match="holds a different sweep") as refused:
            prepare_folder_check(tmp_path, other, resume=True, overwrite=False)
        assert needle in str(refused.value), refused.value
    prepare_folder_check(tmp_path, spec, resume=True, overwrite=False)  # the same: resumable


def test_spec_difference_lists_a_few_fields():
    a = {"x": 1, "t": {"T": 1.0, "dt": 0.01}, "y": [1, 2]}
    b = {"x": 2, "t": {"T": 1.0, "dt": 0.02, "n": 3}, "y": [1, 2]}
    assert spec_difference(a, b) == (
        "t.dt: 0.01 in the folder, 0.02 here; t.n: not set in the folder, 3 here; "
        "x: 1 in the folder, 2 here"
    )
    assert spec_difference(a, b, limit=1).endswith("; and 2 more")


@pytest.mark.slow
def test_pulses_sweep_as_simulate_runs_and_a_full_disk_keeps_the_chunks(
    tmp_path, capsys, monkeypatch
):
    """Two pulses on a 5-point grid: every scenario equals `simulate` with those pulses.
    A disk that fills when `sweep.nc` is written ends in exit 1 naming ENOSPC, the chunks
    are kept, and --resume finishes from them."""
    spec = tmp_path / "push.toml"
    spec.write_text(
        'controllers = ["hsmc"]\n[grid]\ntheta_b0 = [0.0, 0.2, 5]\n[config]\nT = 0.1\n'
        "[realism]\n" + "".join(f"{k} = {list(v)}\n" for k, v in PULSES.items())
    )
    out = tmp_path / "out"
    argv = ["sweep", "--spec", str(spec), "--chunk-size", "2", "--out", str(out), "--quiet"]
    argv += ["--stop-at", "horizon"]  # one compiled program, not early exit's three

    def full(self, *args, **kwargs):
        raise RuntimeError("NetCDF: HDF error")

    class Statvfs:
        f_bavail, f_frsize = 0, 4096

    with monkeypatch.context() as mp:
        mp.setattr(xr.Dataset, "to_netcdf", full)
        mp.setattr(_space.os, "statvfs", lambda path: Statvfs())
        assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"[Errno {errno.ENOSPC}]" in err and "ENOSPC" in err, err
    assert "finished chunks are kept" in err
    assert len(list((out / "chunks").glob("*.npz"))) == 3 and not (out / "sweep.nc").exists()
    assert main([*argv, "--resume"]) == 0
    ds = load_dataset(out)
    push = jc.Push(**{k.removeprefix("push_"): v for k, v in PULSES.items()})
    for i, theta in enumerate(ds.theta_b0.values):
        one = run_scenario(
            "conventional", "hsmc", theta_b0=float(theta), config=SHORT, push=push, record=False
        )
        for name in jc.sim.METRIC_NAMES:  # as test_sweep's points against single runs
            np.testing.assert_allclose(
                ds[name].values[0, i], one.metrics[name], rtol=1e-12, atol=0, err_msg=name
            )
    none = run_scenario("conventional", "hsmc", theta_b0=0.05, config=SHORT)
    assert ds.max_abs_theta_b.values[0, 1] != float(none.metrics["max_abs_theta_b"])  # pushed
    assert json.loads(ds.attrs["spec"])["realism"]["push_force"] == [50.0, -50.0]
