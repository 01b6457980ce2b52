"""The command line: outputs that can be checked outside Python, and bad input refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jaxchair
from jaxchair.cli import main


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def gains_files(tmp_path: Path) -> dict[str, Path]:
    files = {
        "hsmc": tmp_path / "hsmc.json",
        "bad_json": tmp_path / "bad.json",
        "no_controller": tmp_path / "none.json",
        "bad_value": tmp_path / "bad_value.json",
    }
    files["hsmc"].write_text(json.dumps({"controller": "hsmc", "gains": {"c1": 1.5}}))
    files["bad_json"].write_text("{not json")
    files["no_controller"].write_text(json.dumps({"gains": {"c1": 1.0}}))
    files["bad_value"].write_text(json.dumps({"controller": "qsmc", "gains": {"c1": "big"}}))
    return files


BAD_ARGS = [
    (["simulate", "--theta-b0", "abc"], "not a number"),
    (["simulate", "--theta-b0", "nan"], "finite"),
    (["simulate", "--T", "-1"], "SimConfig.T"),
    (["simulate", "--dt", "0"], "SimConfig.dt"),
    (["simulate", "--T", "1.0005"], "whole number of dt"),
    (["simulate", "--controller", "pid"], "unknown controller"),
    (["simulate", "--model", "unicycle"], "invalid choice"),
    (["simulate", "--model", "conventional", "--controller", "qsmc"], "written for the 'pendulum'"),
    (["simulate", "--param", "m_b=-5"], "PhysicalParams.m_b"),
    (["simulate", "--param", "r=0"], "PhysicalParams.r"),
    (["simulate", "--param", "mass=1"], "unknown physical parameter 'mass'"),
    (["simulate", "--param", "m_b"], "NAME=VALUE"),
    (["simulate", "--plant-delta", "zz=1"], "unknown physical parameter 'zz'"),
    (["simulate", "--delta-m-b", "-60"], "PhysicalParams.m_b"),
    (["simulate", "--gain", "eps1=0"], "QSMCGains.eps1"),
    (["simulate", "--gain", "zeta=1"], "unknown gain"),
    (["simulate", "--control-every", "0"], "must be >= 1"),
    (["simulate", "--control-every", "7", "--T", "1"], "control periods"),
    (["simulate", "--precision", "float16"], "invalid choice"),
    (["simulate", "--theta-fall", "-1"], "theta_fall"),
    (["reproduce", "--case", "3"], "invalid choice"),
    (["reproduce", "--T", "0"], "SimConfig.T"),
    (["frobnicate"], "invalid choice"),
    ([], "required"),
]


@pytest.mark.parametrize(
    ("argv", "needle"), BAD_ARGS, ids=[" ".join(a) or "none" for a, _ in BAD_ARGS]
)
def test_bad_arguments_exit_2_with_one_line(capsys, argv, needle):
    code, out, err = run_cli(capsys, *argv)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("jaxchair: error:")
    assert needle in lines[0]


@pytest.mark.parametrize(
    ("key", "argv", "needle"),
    [
        ("missing", ["simulate", "--gains", "{missing}"], "does not exist"),
        ("bad_json", ["simulate", "--gains", "{bad_json}"], "is not readable"),
        ("hsmc", ["simulate", "--gains", "{hsmc}"], "is for controller 'hsmc', not 'qsmc'"),
        ("bad_value", ["simulate", "--gains", "{bad_value}"], "c1: must be a number"),
        ("no_controller", ["reproduce", "--gains", "{no_controller}"], "names no controller"),
    ],
)
def test_bad_gains_files(capsys, tmp_path, gains_files, key, argv, needle):
    path = gains_files.get(key, tmp_path / "missing.json")
    argv = [a.replace("{" + key + "}", str(path)) for a in argv]
    code, _, err = run_cli(capsys, *argv)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and needle in err


def test_output_path_that_is_a_folder_is_refused(capsys, tmp_path):
    code, _, err = run_cli(capsys, "simulate", "--T", "0.01", "--out", str(tmp_path))
    assert code == 2 and "is a folder" in err


def test_console_script_reports_one_line_no_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "jaxchair", "simulate", "--param", "m_w=0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip() == "jaxchair: error: PhysicalParams.m_w: must be > 0, got 0.0"


def test_simulate_writes_npz_and_json_matching_the_library(capsys, tmp_path):
    npz, js = tmp_path / "run.npz", tmp_path / "run.json"
    argv = ["simulate", "--model", "conventional", "--theta-b0", "0.15", "--omega-d", "5"]
    code, out, _ = run_cli(
        capsys, *argv, "--delta-m-b", "3", "--T", "0.5", "--out", str(npz), "--json", str(js)
    )
    assert code == 0 and out == ""
    doc = json.loads(js.read_text())
    assert doc["controller"] == "hsmc" and doc["model"] == "conventional"
    assert doc["inputs"] == {"theta_b0": 0.15, "omega_d": 5.0, "delta_m_b": 3.0}
    assert set(doc["metrics"]) == set(jaxchair.sim.METRIC_NAMES)
    assert doc["metrics"]["t_fall"] is None  # NaN is null in strict JSON

    with np.load(npz, allow_pickle=False) as data:
        traj = {k: data[k] for k in data.files}
    n = 500
    assert traj["t"].shape == (n,) and traj["q"].shape == (n, 2) and traj["tau"].shape == (n, 1)
    for key in ("dq", "power", "sigma1", "sigma2", "sigma_s", "alive", "q_final", "dq_final"):
        assert key in traj
    assert str(traj["controller"]) == "hsmc"
    np.testing.assert_allclose(traj["power"][:, 0], traj["tau"][:, 0] * traj["dq"][:, 1])

    # The same scenario through the library gives the same numbers.
    model, controller = jaxchair.conventional(), jaxchair.hsmc()
    scenario = jaxchair.make_scenario(model, theta_b0=0.15, omega_d=5.0, delta_m_b=3.0)
    result = jaxchair.simulate(
        model, controller, scenario, config=jaxchair.SimConfig(T=0.5), record=True
    )
    metrics = jaxchair.sim.metrics_to_python(result.metrics)
    assert doc["metrics"]["peak_abs_tau_w"] == pytest.approx(metrics["peak_abs_tau_w"], rel=1e-12)
    np.testing.assert_allclose(traj["q"], np.asarray(result.trajectory["q"]), rtol=1e-12)
    assert abs(traj["dq_final"][1] - metrics["final_dtheta_w"]) < 1e-12


def test_simulate_param_sets_plant_and_nominal(capsys):
    _, base, _ = run_cli(capsys, "simulate", "--T", "0.3")
    code, changed, _ = run_cli(
        capsys, "simulate", "--T", "0.3", "--param", "b=0.1", "--gain", "rho1=0.3"
    )
    assert code == 0
    base, changed = json.loads(base), json.loads(changed)
    assert changed["params"]["b"] == 0.1 and base["params"]["b"] == 0.0
    assert changed["gains"]["rho1"] == 0.3 and changed["gains"]["c2"] == 0.4
    assert changed["metrics"]["peak_abs_tau_w"] != base["metrics"]["peak_abs_tau_w"]


def test_simulate_float32(capsys):
    code, out, _ = run_cli(capsys, "simulate", "--T", "0.5", "--precision", "float32")
    assert code == 0
    doc = json.loads(out)
    assert doc["config"]["precision"] == "float32"
    assert doc["metrics"]["max_abs_theta_b"] == pytest.approx(0.2, rel=1e-6)


def test_simulate_gains_file_round_trip(capsys, tmp_path, gains_files):
    code, out, _ = run_cli(
        capsys,
        "simulate",
        "--controller",
        "hsmc",
        "--T",
        "0.2",
        "--gains",
        str(gains_files["hsmc"]),
    )
    assert code == 0
    assert json.loads(out)["gains"] == {
        "c1": 1.5,
        "c2": 0.05,
        "alpha": 1.0,
        "beta": 0.03,
        "k1": 1.0,
        "k2": 0.36,
    }


def test_reproduce_short_horizon_writes_everything(capsys, tmp_path):
    out_dir = tmp_path / "rep"
    code, out, _ = run_cli(capsys, "reproduce", "--out", str(out_dir), "--T", "1")
    assert code == 0 and str(out_dir) in out
    summary = json.loads((out_dir / "summary.json").read_text())
    assert set(summary) == {"1", "2"}
    for case in summary.values():
        assert set(case) == {"hsmc", "qsmc"}
        for metrics in case.values():
            assert set(metrics) == set(jaxchair.sim.METRIC_NAMES)
    for number in range(2, 22):
        case = 1 if number < 12 else 2
        assert len(list((out_dir / f"case{case}").glob(f"fig{number:02d}_*.png"))) == 1
    assert (out_dir / "overview.png").stat().st_size > 10_000
    report = (out_dir / "report.md").read_text()
    for claim in (
        "Pitch angle",
        "Wheel speed reaches",
        "sliding surfaces",
        "Wheel torque similar",
        "Wheel power much smaller",
        "negligible",
        "Pendulum angle",
        "Claim 8",
    ):
        assert claim in report
    # Case 2 is a robustness claim the simulation must judge, not echo.
    assert "Verdict: **does not hold**" in report


def test_bench_quick_writes_table_and_json(capsys, tmp_path):
    out = tmp_path / "bench.json"
    code, printed, _ = run_cli(capsys, "bench", "--quick", "--out", str(out))
    assert code == 0
    result = json.loads(out.read_text())
    assert result["settings"]["controller"] == "qsmc"
    assert "scen-steps/s" in printed and "WRONG" not in printed
    assert main(["bench", "--quick", "--out", str(tmp_path)]) == 2


def test_gains_and_trajectory_files_round_trip(tmp_path):
    from jaxchair.io._files import load_gains, load_trajectory_npz, save_gains

    controller = jaxchair.qsmc()
    gains = controller.make_gains(rho1=0.31, eps2=0.07)
    save_gains(tmp_path / "g.json", controller, gains)
    assert json.loads((tmp_path / "g.json").read_text())["controller"] == "qsmc"
    assert load_gains(tmp_path / "g.json", controller) == gains
    with pytest.raises(ValueError, match="is for controller 'qsmc', not 'hsmc'"):
        load_gains(tmp_path / "g.json", jaxchair.hsmc())

    model = jaxchair.pendulum()
    result = jaxchair.simulate(
        model, controller, jaxchair.make_scenario(model), gains, jaxchair.SimConfig(T=0.05)
    )
    from jaxchair.io._files import save_trajectory_npz

    save_trajectory_npz(
        tmp_path / "t.npz", result.trajectory, result.final_state, {"model": "pendulum"}
    )
    back = load_trajectory_npz(tmp_path / "t.npz")
    np.testing.assert_array_equal(back["q"], np.asarray(result.trajectory["q"]))
    np.testing.assert_array_equal(back["dq_final"], np.asarray(result.final_state.dq))
    assert str(back["model"]) == "pendulum"


def test_boundary_command_writes_the_boundary_and_its_map(tmp_path, capsys):
    out = tmp_path / "boundary"
    args = ["boundary", "--controllers", "hsmc", "--theta-b0=0.0:0.4:3", "--delta-m-b=-30:40:8"]
    args += ["--omega-d", "10", "--T", "5", "--search", "delta_m_b", "--tol", "1.0", "--quiet"]
    code, stdout, _ = run_cli(capsys, *args, "--out", str(out))
    assert code == 0
    assert "simulations instead of" in stdout
    ds = jaxchair.load_dataset(out / "boundary.nc")
    assert ds.attrs["n_simulations"] < ds.attrs["grid_equivalent_simulations"]
    assert (out / "boundary_map.png").stat().st_size > 0


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--search", "omega_d", "--tol", "1"], "--search"),
        (["--search", "delta_m_b", "--tol", "0"], "tol must be > 0"),
    ],
)
def test_boundary_command_refuses_bad_input(tmp_path, capsys, extra, message):
    args = ["boundary", "--theta-b0=0:0.4:3", "--delta-m-b=-30:40:8", *extra]
    code, _, err = run_cli(capsys, *args, "--out", str(tmp_path / "b"))
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
