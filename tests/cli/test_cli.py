"""The command line: outputs that can be checked outside Python, and bad input refused."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import jaxchair
from jaxchair.cli import UsageError, build_parser, main
from jaxchair.cli._types import Axis, Grammar, parse_value

pytestmark = pytest.mark.cli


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
    (["simulate", "--plant", "zz=1"], "unknown physical parameter 'zz'"),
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


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_simulate_float32(capsys):
    code, out, _ = run_cli(capsys, "simulate", "--T", "0.5", "--precision", "float32")
    assert code == 0
    doc = json.loads(out)
    assert doc["config"]["precision"] == "float32"
    assert doc["metrics"]["max_abs_theta_b"] == pytest.approx(0.2, rel=1e-6)


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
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


# --- one grammar per flag: the shared option groups (jaxchair/cli/_options.py) ------------

SCENARIO_FLAGS = ["--theta-b0", "--delta-m-b", "--omega-d"]
CONFIG_FLAGS = ["--T", "--dt", "--control-every", "--delay-periods", "--theta-fall"]
CONFIG_FLAGS += ["--theta-p-max"]
REALISM_FLAGS = ["--tau-w-max", "--tau-p-max", "--motor-lag"]
PAIR_NAMES = {"--noise": "theta_b", "--plant": "l", "--param": "l", "--gain": "c1"}
SWEPT = dict.fromkeys([*SCENARIO_FLAGS, *REALISM_FLAGS, "--noise", "--plant", "--gain"], "axis")
SWEEP_GRAMMAR = {**SWEPT, **dict.fromkeys([*CONFIG_FLAGS, "--param"], "value")}
GRAMMAR = {  # what each command takes: one value, START:STOP:COUNT (axis), LOW:HIGH (box)
    "simulate": dict.fromkeys(SWEEP_GRAMMAR, "value"),
    "sweep": SWEEP_GRAMMAR,
    "boundary": SWEEP_GRAMMAR,
    "tune": {
        **dict.fromkeys([*SCENARIO_FLAGS, "--plant"], "box"),
        **dict.fromkeys([*REALISM_FLAGS, "--noise", "--gain", "--theta-p-max"], "value"),
        **dict.fromkeys(["--T", "--dt", "--control-every", "--delay-periods"], "value"),
    },
    "reproduce": {"--T": "value", "--dt": "value"},
}
REQUIRED = {"boundary": ["--search", "theta_b0", "--tol", "0.1"]}


@given(
    st.sampled_from([(c, f) for c, flags in GRAMMAR.items() for f in flags]),
    st.sampled_from(["axis", "box"]),
    st.floats(0, 100),
    st.floats(0, 100),
    st.integers(1, 50),
)
def test_a_range_is_taken_only_where_the_command_sweeps_or_samples(case, form, a, b, n):
    """A range parses where the command's grammar takes it (a grid axis in sweep and
    boundary, a box in tune) and is refused, naming the flag, everywhere else."""
    command, flag = case
    token = f"{a!r}:{b!r}:{n}" if form == "axis" else f"{a!r}:{b!r}"
    name = PAIR_NAMES.get(flag)
    value = token if name is None else f"{name}={token}"
    argv = [command, *REQUIRED.get(command, []), f"{flag}={value}"]
    grammar = GRAMMAR[command][flag]
    if grammar != form:
        with pytest.raises(UsageError) as refused:
            build_parser().parse_args(argv)
        message = str(refused.value)
        assert f"argument {flag}:" in message and "\n" not in message
        assert ("takes one value" if grammar == "value" else "expected") in message
        return
    args = build_parser().parse_args(argv)
    parsed = getattr(args, flag.lstrip("-").replace("-", "_"))
    if name is not None:
        assert parsed == [(f"noise_{name}" if flag == "--noise" else name, parsed[0][1])]
        parsed = parsed[0][1]
    assert parsed == (Axis(a, b, n) if form == "axis" else (a, b))


@given(st.floats(allow_nan=False, allow_infinity=False), st.floats(-1e6, 1e6))
def test_one_value_is_one_value_in_every_grammar(a, b):
    for grammar in Grammar:
        assert parse_value(repr(a), grammar) == a
    assert parse_value(f"{a!r}:{b!r}:3", Grammar.AXIS) == Axis(a, b, 3)
    assert parse_value(f"{a!r}:{b!r}", Grammar.BOX) == (a, b)
    for text, grammar in ((f"{a!r}:{b!r}", Grammar.AXIS), (f"{a!r}:{b!r}:3", Grammar.BOX)):
        with pytest.raises(argparse.ArgumentTypeError, match="expected"):
            parse_value(text, grammar)


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["simulate", "--tau-w-max", "0:100:3"], "--tau-w-max"),
        (["simulate", "--theta-b0", "-0.3:0.3:5"], "--theta-b0"),
        (["simulate", "--noise", "theta_b=0:0.1:2"], "--noise"),
        (["simulate", "--plant", "l=0.25:0.35"], "--plant"),
        (["simulate", "--gain", "c1=1:2:3"], "--gain"),
        (["tune", "--motor-lag", "0:0.1"], "--motor-lag"),
        (["sweep", "--theta-b0", "0:1:3", "--T", "1:5:3"], "--T"),
    ],
    ids=lambda v: " ".join(v) if isinstance(v, list) else None,
)
def test_a_range_where_one_value_is_taken_exits_2_naming_the_flag(capsys, argv, flag):
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert f"argument {flag}: takes one value" in err and "not a range" in err


def test_a_shared_flag_reads_the_same_in_every_command():
    """Defined once (jaxchair/cli/_options.py): the same help wherever a flag appears, but
    for its default and its grammar (metavar)."""
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    helps: dict[str, set[str]] = {}
    for parser in sub.choices.values():
        for action in parser._actions:
            for flag in action.option_strings:
                if action.help != argparse.SUPPRESS:
                    helps.setdefault(flag, set()).add(action.help.split(" (default")[0])
    own = {"-h", "--help", "--out", "--controller", "--case"}  # each command says its own
    differ = {flag: h for flag, h in helps.items() if len(h) > 1 and flag not in own}
    assert not differ
    assert {"--T", "--tau-w-max", "--noise", "--plant", "--gains", "--seed"} <= set(helps)


TUNE_STEP = ["tune", "--steps", "1", "--batch", "4", "--validation", "4", "--eval-every", "1"]
TUNE_STEP += ["--baseline", "none", "--heldout", "none", "--T", "0.3", "--quiet"]


@pytest.mark.slow
def test_tune_tau_w_max_clips_the_wheel_torque(capsys, tmp_path):
    """As in simulate and sweep, --tau-w-max saturates the actuator (in training, validation
    and the check run); the objective judges against its own --limit-tau-w."""
    out = tmp_path / "t"
    argv = [*TUNE_STEP, "--tau-w-max", "1", "--limit-tau-w", "500", "--out", str(out)]
    code, _, err = run_cli(capsys, *argv)
    assert code == 0, err
    job = json.loads((out / "job.json").read_text())
    assert job["box"]["realism"] == {"tau_w_max": 1.0}
    assert job["objective"]["tau_w_max"] == 500.0 and job["objective"]["tau_p_max"] == 50.0
    check = json.loads((out / "summary.json").read_text())["check"]["metrics"]
    assert check["peak_abs_tau_w"] <= 1.0 and check["saturated_fraction"] > 0.5


@pytest.mark.parametrize(
    ("extra", "realism", "limits"),
    [
        ([], {}, (150.0, 50.0)),  # TuneObjective's defaults; nothing clips
        (["--limit-tau-w", "90"], {}, (90.0, 50.0)),  # judged only
        (["--saturate"], {"tau_w_max": 150.0, "tau_p_max": 50.0}, (150.0, 50.0)),
        (["--saturate", "--tau-w-max", "60"], {"tau_w_max": 60.0, "tau_p_max": 50.0}, (150, 50)),
        (["--tau-p-max", "5", "--noise", "theta_b=0.01"], {"tau_p_max": 5.0}, (150.0, 50.0)),
    ],
)
def test_tune_clips_with_the_realism_flags_and_judges_with_the_limit_flags(extra, realism, limits):
    from jaxchair.cli.tune import build_tune_job

    job = build_tune_job(build_parser().parse_args(["tune", *extra]))
    magnitudes = job.box.realism.magnitudes
    assert {k: v for k, v in magnitudes.items() if not k.startswith("noise")} == realism
    assert (job.objective.tau_w_max, job.objective.tau_p_max) == limits


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["simulate", "--seed", "3"], ["argument --seed:", "--noise-seed"]),
        (["simulate", "--plant-delta", "b_w=0.2"], ["--plant-delta", "--plant NAME=VALUE"]),
        (["tune", "--param", "l=0.3:0.4"], ["argument --param:", "--plant NAME=LOW:HIGH"]),
        (["tune", "--weight", "tau_w_max=90"], ["not a weight", "--limit-tau-w"]),
        (["tune", "--weight", "theta_p_max=1"], ["not a weight", "--theta-p-max"]),
        (["simulate", "--gains", "a.json", "--gains", "b.json"], ["one controller"]),
    ],
)
def test_moved_flags_are_refused_saying_what_to_use(capsys, argv, needles):
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert all(n in err for n in needles), err


@pytest.mark.slow
def test_simulate_noise_seed_seeds_the_noise(capsys):
    argv = ["simulate", "--T", "0.3", "--noise", "theta_b=0.02"]
    runs = []
    for seed in ("1", "1", "2"):
        code, out, _ = run_cli(capsys, *argv, "--noise-seed", seed)
        assert code == 0
        runs.append(json.loads(out))
    assert runs[0]["metrics"] == runs[1]["metrics"] != runs[2]["metrics"]
    assert runs[0]["config"]["seed"] == 1  # the key the golden outputs were recorded with


@pytest.mark.slow
def test_plant_means_the_same_in_simulate_and_sweep(capsys, tmp_path):
    """--plant (plant only) and the realism flags give one run the same numbers whether
    simulate runs it or a one-point sweep does."""
    common = ["--T", "0.5", "--plant", "l=0.35", "--plant", "b_w=0.2", "--tau-w-max", "40"]
    common += ["--noise", "dtheta_b=0.05", "--noise-seed", "7", "--param", "b=0.05"]
    code, out, _ = run_cli(capsys, "simulate", "--controller", "qsmc", "--omega-d", "5", *common)
    assert code == 0
    doc = json.loads(out)
    assert doc["plant"] == {"l": 0.35, "b_w": 0.2}
    assert doc["params"]["l"] == 0.3 and doc["params"]["b"] == 0.05  # the nominal model
    sweep = ["sweep", "--controllers", "qsmc", "--theta-b0", "0.2:0.2:1", "--omega-d", "5"]
    code, _, err = run_cli(capsys, *sweep, *common, "--quiet", "--out", str(tmp_path / "s"))
    assert code == 0, err
    ds = jaxchair.load_dataset(tmp_path / "s" / "sweep.nc")
    for name, value in doc["metrics"].items():
        swept = ds[name].sel(controller="qsmc").values.ravel()[0]
        if isinstance(value, bool):
            assert bool(swept) == value, name
        elif value is not None:
            np.testing.assert_allclose(swept, value, rtol=1e-12, atol=1e-15, err_msg=name)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["simulate", "--noise", "theta_b=0.1", "--noise", "noise_theta_b=0.2"], "--noise: "),
        (["simulate", "--gain", "c1=1", "--gain", "c1=2"], "--gain: c1 is given twice"),
        (["simulate", "--plant", "l=0.3", "--plant", "l=0.4"], "--plant: l is given twice"),
        (["simulate", "--param", "l=0.3", "--param", "l=0.4"], "--param: l is given twice"),
        (["tune", "--plant", "l=0.3:0.4", "--plant", "l=0.2:0.3"], "--plant: l is given twice"),
        (["sweep", "--noise", "theta_b=0:0.1:3", "--noise", "theta_b=0:0.2:3"], "given twice"),
        (["sweep", "--theta-b0", "0:1:2", "--plant", "l=0.3", "--axis", "l=0.2:0.4:2"], "l is"),
    ],
)
def test_a_name_given_twice_is_refused_not_overwritten(argv, needle, capsys):
    """The last of two NAME=VALUE flags for one name used to win silently."""
    assert main([*argv, "--T", "0.05"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
