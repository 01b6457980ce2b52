"""`jaxchair sensitivity` at the boundary: every input judged before compute, bad input in one
line with exit 2 (property-based over its real flags, as tests/test_input.py does for all
commands), and one small run end to end."""

from __future__ import annotations

import argparse
import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxchair import cli


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def sandbox(tmp_path, monkeypatch):
    """A working folder, and compute replaced by a marker: only the judging runs."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "q.json").write_text('{"controller": "qsmc", "gains": {"c1": 1.5}}')
    reached: list = []
    monkeypatch.setattr(cli._app, "computing", lambda *a, **k: reached.append(a) or 0)
    return reached


GOOD = ["sensitivity", "--range", "delta_m_b=-20:20", "--range", "l=0.25:0.35", "--T", "0.1"]


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--range", "colour=0:1"], "unknown range 'colour'"),
        (["--range", "m_p=20:10"], "LOW must be < HIGH"),
        (["--range", "m_p=10:10"], "LOW must be < HIGH"),
        (["--range", "m_p=10"], "expected NAME=LOW:HIGH"),
        (["--range", "m_p=1:2:3"], "NAME=LOW:HIGH"),
        (["--range", "l=0.2:0.3"], "l is given twice"),
        (["--samples", "4"], "power of 2 and at least 8"),
        (["--samples", "100"], "power of 2"),
        (["--samples", "0"], "must be >= 1"),
        (["--outputs", "balanced,speed"], "output 'speed' is not a metric"),
        (["--outputs", "balanced,balanced"], "give each metric once"),
        (["--condition", "fell"], "invalid choice"),
        (["--plant", "l=0.3"], "'l' is both swept and fixed"),
        (["--delta-m-b", "5"], "'delta_m_b' is both swept and fixed"),
        (["--range", "m_w=-1:1"], "PhysicalParams.m_w"),
        (["--range", "noise_theta_b=-0.1:0.1"], "noise_theta_b"),
        (["--controllers", "pid"], "unknown controller 'pid'"),
        (["--controllers", "hsmc,qsmc", "--range", "rho1=0.1:0.3"], "unknown range 'rho1'"),
        (["--theta-b0", "0:1:3"], "takes one value in this command"),
        (["--resume", "--overwrite"], "exclude each other"),
        (["--resume"], "nothing to resume"),
        (["--out", "/proc/jaxchair/s"], "cannot be written"),
        (["--gains", "missing.json"], "missing.json"),
    ],
)
def test_bad_input_exits_2_in_one_line_before_compute(capsys, sandbox, tmp_path, extra, needle):
    code, _, err = _cli(capsys, *GOOD, *extra)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("jaxchair: error: "), err
    assert needle in err, err
    assert not sandbox and not (tmp_path / "jaxchair-results").exists()


def test_no_range_is_refused(capsys, sandbox):
    code, _, err = _cli(capsys, "sensitivity", "--T", "0.1")
    assert code == 2 and "give at least one --range" in err, err


def test_a_good_command_line_reaches_compute(capsys, sandbox):
    code, _, err = _cli(capsys, *GOOD, "--samples", "8", "--gains", "q.json", "--noise-seed", "3")
    assert code == 0 and len(sandbox) == 1, err


def _flags() -> list[argparse.Action]:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    command = sub.choices["sensitivity"]
    return [a for a in command._actions if a.option_strings and a.dest not in ("help", "debug")]


FLAGS = _flags()
TOKENS = [
    "0",
    "1",
    "8",
    "16",
    "-1",
    "0.3",
    "1e300",
    "nan",
    "inf",
    "abc",
    "",
    "0:1",
    "1:0",
    "0:1:3",
    "l=0.25:0.35",
    "m_p=10:20",
    "delta_m_b=-30:40",
    "theta_b0=0.2",
    "noise_theta_b=0:0.01",
    "c1=1:2",
    "rho1=0:1",
    "x=0:1",
    "=0:1",
    "theta_b=0.01",
    "balanced",
    "balanced,energy_w",
    "t_fall,balanced",
    "speed",
    "hsmc",
    "qsmc,lqr_pm",
    "pid",
    "q.json",
    "missing.json",
    "/proc/jaxchair/out",
]


@st.composite
def command_lines(draw: st.DrawFn) -> list[str]:
    argv = ["sensitivity"]
    if draw(st.booleans()):
        argv += ["--range", draw(st.sampled_from(["l=0.25:0.35", "delta_m_b=-20:20"]))]
    for action in draw(st.lists(st.sampled_from(FLAGS), max_size=5)):
        argv.append(action.option_strings[-1])
        if action.nargs != 0:
            argv.append(draw(st.sampled_from(TOKENS + [str(c) for c in action.choices or []])))
    return argv


@given(command_lines())
def test_every_command_line_is_judged_before_compute(capsys, sandbox, argv):
    sandbox.clear()
    code = cli.main(argv)
    _, err = capsys.readouterr()
    assert "Traceback" not in err
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("jaxchair: error: "), (argv, err)
        assert not sandbox
    else:
        assert code == 0 and len(sandbox) == 1, (argv, code, err)


@pytest.mark.slow
def test_a_small_analysis_runs_end_to_end(capsys, tmp_path):
    out = tmp_path / "s"
    argv = [*GOOD, "--range", "m_p=10:20", "--controllers", "hsmc", "--samples", "8"]
    code, stdout, err = _cli(capsys, *argv, "--quiet", "--out", str(out))
    assert code == 0, err
    indices = json.loads((out / "indices.json").read_text())
    assert set(indices["hsmc"]) == {"balanced", "max_abs_theta_b", "energy_w", "peak_abs_power_w"}
    assert indices["hsmc"]["energy_w"]["m_p"]["ST"] == 0.0  # no pendulum on this chair
    assert "hsmc energy_w:" in stdout and "wrote" in stdout
    assert (out / "sensitivity_hsmc.png").exists() and (out / "sweep" / "sweep.nc").exists()
    code, _, err = _cli(capsys, *argv, "--quiet", "--out", str(out))
    assert code == 2 and "--resume" in err, err
