"""The hostile audit's findings that its own cases cannot keep in the suite, as regressions.

Each test id is the audit case (`tools/hostile_audit.py`) whose defect it keeps fixed. The
audit runs these cases as processes of their own: a size or horizon refused only by a
check on the counts (a lost check would allocate it all, so the audit guards it with an
RSS watchdog), a run of years (judged at a timeout), a multi-process start, a bench that
computes before it writes; or it needs a 30 s tuning run as its fixture. Here every one runs
in this process in milliseconds: the compute stage (`jaxchair.cli._app.computing`, the CLI's
one seam for it) is replaced by a recorder, so a lost check fails the test instead of
starting the run, and a tuning run's folder is laid out from the files such a run writes.

`ELSEWHERE` names the test that already keeps each other such case; `tests/test_hostile.py`
checks that every case the suite does not run itself is listed here or there.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import jaxchair._validate as validate
from jaxchair import cli
from jaxchair.cli.tune import build_tune_job

pytestmark = pytest.mark.cli

TUNE_TINY = [
    "tune", "--steps", "1", "--batch", "2", "--validation", "2", "--eval-every", "1",
    "--T", "0.02", "--baseline", "none", "--heldout", "none", "--quiet",
]  # fmt: skip
SWEEP = ["sweep", "--controllers", "qsmc", "--theta-b0", "0:0.2:3", "--T", "0.02", "--quiet"]
BOUNDARY = [
    "boundary", "--controllers", "qsmc", "--theta-b0", "0:0.2:3", "--delta-m-b", "-30:40:3",
    "--search", "delta_m_b", "--T", "0.02", "--quiet", "--tol", "20",
]  # fmt: skip
HUGE = "1" + "0" * 30  # 10^30: an integer no int64 holds
STEPS = "a run may have at most 1e+08"


@pytest.fixture
def stage(tmp_path, monkeypatch):
    """A sandbox: cwd `tmp_path`, the machine's memory pinned at 16 GiB (the refusals do not
    depend on this machine), and the compute stage replaced by a recorder of its calls."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(validate, "physical_memory_bytes", lambda: 16 * 2**30)
    reached: list[tuple] = []
    monkeypatch.setattr(cli._app, "computing", lambda *a, **k: reached.append(a) or 0)
    return reached


def _run(capsys, argv: list[str]) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# -- sizes and horizons: refused in one line, from the counts, before any compute ----------
# (the audit's `memory`, `timeout` and `backend` cases; before issue 13 these were overflow
# tracebacks, runs of years without a word, or out-of-memory kills)

REFUSED = [
    pytest.param(
        ["simulate", "--T", "0.02", "--delay-periods", HUGE],
        f"SimConfig.delay_periods: must be an integer >= 0, got {HUGE}",
        id="range-sim-delay-huge-int",
    ),
    pytest.param(
        ["simulate", "--T", "0.02", "--control-every", HUGE],
        f"SimConfig.control_every: must be an integer >= 1, got {HUGE}",
        id="range-sim-control-every-huge",
    ),
    pytest.param(
        [*SWEEP, "--T", "1e300", "--out", "o"],
        f"SimConfig.T: T / dt = 1e+300 / 0.001 is 1e+303 steps; {STEPS}",
        id="range-sweep-T-1e300",
    ),
    pytest.param(
        [*SWEEP, "--dt", "1e-300", "--out", "o"],
        f"SimConfig.T: T / dt = 0.02 / 1e-300 is 2e+298 steps; {STEPS}",
        id="range-sweep-dt-1e-300",
    ),
    pytest.param(
        [*SWEEP, "--delay-periods", "1000000000", "--out", "o"],
        "SimConfig.delay_periods: 1000000000 is longer than the run's 20 control periods",
        id="range-sweep-delay-1e9",
    ),
    pytest.param(
        [*SWEEP[:4], "0:0.2:10000", "--delta-m-b", "0:1:10000", "--omega-d", "0:1:10000"]
        + ["--T", "0.02", "--quiet", "--out", "o"],
        "sweep spec: the grid has 10000 x 10000 x 10000 = 1e+12 points; at most 2.15e+09",
        id="range-sweep-three-axes-10000",
    ),
    pytest.param(
        ["sweep", "--controllers", "qsmc", "--random", "theta_b0=uniform:0:0.2"]
        + ["--samples", "1000000000000", "--T", "0.02", "--quiet", "--out", "o"],
        "sweep spec: samples must be an integer in [1, 2147483647], got 1000000000000",
        id="range-sweep-samples-1e12",
    ),
    pytest.param(
        [*SWEEP, "--coordinator", "localhost:1", "--num-processes", "2", "--process-id", "5"],
        "--process-id must be in [0, 2), got 5",
        id="range-sweep-process-id",
    ),
    pytest.param(
        [*BOUNDARY, "--T", "1e300"],
        f"SimConfig.T: T / dt = 1e+300 / 0.001 is 1e+303 steps; {STEPS}",
        id="range-boundary-T-1e300",
    ),
    pytest.param(
        [*TUNE_TINY[:-3], "--heldout", "100000x100000", "--quiet"],
        "sweep spec: the grid has 100000 x 100000 = 1e+10 points; at most 2.15e+09",
        id="range-tune-heldout-huge",
    ),
    pytest.param(
        [*TUNE_TINY, "--train-T", "1e300"],
        f"SimConfig.T: T / dt = 1e+300 / 0.001 is 1e+303 steps; {STEPS}",
        id="range-tune-train-T-1e300",
    ),
    pytest.param(
        [*TUNE_TINY, "--delay-periods", "1000000000"],
        "SimConfig.delay_periods: 1000000000 is longer than the run's 20 control periods",
        id="range-tune-delay-1e9",
    ),
    pytest.param(
        [*TUNE_TINY, "--T", "1e12"],
        f"SimConfig.T: T / dt = 1e+12 / 0.001 is 1e+15 steps; {STEPS}",
        id="range-tune-T-1e12",
    ),
    pytest.param(
        ["reproduce", "--T", "1e300", "--case", "1", "--out", "r"],
        f"SimConfig.T: T / dt = 1e+300 / 0.001 is 1e+303 steps; {STEPS}",
        id="range-reproduce-T-1e300",
    ),
    pytest.param(
        ["reproduce", "--T", "1e12", "--case", "1", "--out", "r"],
        f"SimConfig.T: T / dt = 1e+12 / 0.001 is 1e+15 steps; {STEPS}",
        id="range-reproduce-T-1e12",
    ),
]


@pytest.mark.parametrize(("argv", "message"), REFUSED)
def test_too_large_or_too_long_is_refused_in_one_line_before_compute(
    capsys, tmp_path, stage, argv, message
):
    code, out, err = _run(capsys, argv)
    assert (code, out, err) == (2, "", f"jaxchair: error: {message}\n")
    assert stage == [], "the command reached its compute stage"
    assert list(tmp_path.iterdir()) == [], "a refused command wrote files"


# -- a tuning run's folder is no other command's, and no tuning run's without --overwrite --
# (the audit builds a real tuning run, 30 s, as these cases' fixture; a tuning run of
# TUNE_TINY writes exactly these files)


def _tuning_folder(folder: Path) -> dict[str, bytes]:
    """Lay out what `jaxchair tune TUNE_TINY --out folder` writes; returns its files."""
    folder.mkdir()
    job = build_tune_job(cli.build_parser().parse_args(TUNE_TINY)).to_dict()
    files = {
        "job.json": json.dumps(job, indent=2).encode(),
        "gains.json": b'{"controller": "qsmc", "gains": {"c1": 1.0}}\n',
        "history.json": b"[]\n",
        "summary.json": b'{"controller": "qsmc"}\n',
        "report.md": b"# Tuning report\n",
        "checkpoint.npz": b"PK\x05\x06" + bytes(18),  # an empty zip archive
        "objective.png": b"\x89PNG\r\n\x1a\n",
    }
    for name, data in files.items():
        (folder / name).write_bytes(data)
    return files


FOREIGN = "('checkpoint.npz', 'gains.json' and 5 more); move them away or choose another folder"
TUNE_FOLDER = [
    pytest.param(
        [*BOUNDARY, "--out", "o"],
        f"output folder 'o' holds entries a jaxchair boundary does not write {FOREIGN}",
        id="store-boundary-into-tune-folder",
    ),
    pytest.param(
        [*SWEEP, "--out", "o"],
        f"output folder 'o' holds entries a jaxchair sweep does not write {FOREIGN}",
        id="store-sweep-into-tune-folder",
    ),
    pytest.param(
        [*TUNE_TINY, "--out", "o"],
        "--out 'o' already holds a tuning run of qsmc (job.json); pass --resume to finish it, "
        "--overwrite to replace it, or choose another folder",
        id="store-tune-again-no-overwrite",
    ),
    pytest.param(["plot", "o"], "no sweep dataset at 'o/sweep.nc'", id="out-plot-tune-folder"),
]


@pytest.mark.parametrize(("argv", "message"), TUNE_FOLDER)
def test_a_tuning_runs_folder_is_refused_and_left_as_it_was(capsys, tmp_path, stage, argv, message):
    files = _tuning_folder(tmp_path / "o")
    code, out, err = _run(capsys, argv)
    assert (code, out, err) == (2, "", f"jaxchair: error: {message}\n")
    assert stage == [], "the command reached its compute stage"
    left = {p.name: p.read_bytes() for p in (tmp_path / "o").iterdir()}
    assert left == files, "the tuning run's files were changed"


DAMAGED_JOB_JSON = [
    pytest.param("[1, 2]\n", id="store-jobjson-list-overwrite"),
    pytest.param("{{{{\n", id="store-jobjson-garbage-overwrite"),
    pytest.param("", id="store-jobjson-empty-overwrite"),
    pytest.param("[" * 100_000 + "]" * 100_000, id="store-jobjson-deep-overwrite"),
]


@pytest.mark.parametrize("content", DAMAGED_JOB_JSON)
def test_overwrite_replaces_a_damaged_job_json_without_reading_it(capsys, tmp_path, stage, content):
    """--overwrite replaces the folder's tuning run, so a damaged job.json is not read (nor
    refused, nor a traceback): the command goes on to its compute stage, which cleans the
    folder under its lock (`tests/io/test_store.py` checks that a tuning run's files,
    whatever their content, are what that clean removes)."""
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "job.json").write_text(content)
    code, out, err = _run(capsys, [*TUNE_TINY, "--out", "o", "--overwrite"])
    assert (code, out, err) == (0, "", "") and len(stage) == 1


# -- one meaning per flag: tune's clips and judged limits ----------------------------------
# (`job.json` as the audit reads it: box.realism clips, objective judges)


TUNE_LIMITS = [
    # A clip at 0, as simulate and sweep take --tau-w-max 0; the judged limits unchanged.
    pytest.param(["--tau-w-max", "0"], {"tau_w_max": 0.0}, (150.0, 50.0), id="range-tune-tau-w-max-zero"),
    # --saturate clips each motor at its judged limit, as given.
    pytest.param(
        ["--saturate", "--limit-tau-w", "5", "--limit-tau-p", "4"],
        {"tau_w_max": 5.0, "tau_p_max": 4.0},
        (5.0, 4.0),
        id="one-tune-saturate-limits",
    ),
]  # fmt: skip


@pytest.mark.parametrize(("extra", "clip", "judged"), TUNE_LIMITS)
def test_tune_clips_and_judges_what_its_flags_say(capsys, tmp_path, stage, extra, clip, judged):
    argv = [*TUNE_TINY, *extra, "--out", "o"]
    code, out, err = _run(capsys, argv)
    assert (code, out, err) == (0, "", "") and len(stage) == 1  # accepted: it would run
    job = build_tune_job(cli.build_parser().parse_args(argv)).to_dict()
    realism, objective = job["box"]["realism"], job["objective"]
    assert {k: realism.get(k) for k in ("tau_w_max", "tau_p_max") if k in realism} == clip
    assert (objective["tau_w_max"], objective["tau_p_max"]) == judged


GAINS_TAKEN = [
    # The control of one-reproduce-gains-lqr (an LQR file, once silently ignored, now
    # refused): a gains file of reproduce's own controllers is still taken.
    pytest.param('{"controller": "qsmc", "gains": {"c1": 1.5}}', id="one-reproduce-gains-qsmc"),
]


@pytest.mark.parametrize("gains", GAINS_TAKEN)
def test_reproduce_takes_a_gains_file_of_its_own_controller(capsys, tmp_path, stage, gains):
    (tmp_path / "g.json").write_text(gains)
    argv = ["reproduce", "--T", "0.02", "--case", "1", "--gains", "g.json", "--out", "r"]
    code, out, err = _run(capsys, argv)
    assert (code, out, err) == (0, "", "") and len(stage) == 1


# -- the cases other test files keep --------------------------------------------------------

_REFUSES = "tests/test_input.py::test_cli_refuses_before_compute"
_TUNE_FLAGS = (
    "tests/cli/test_cli.py::test_tune_clips_with_the_realism_flags_and_judges_with_the_limit_flags"
)
_OWN_PROCESS = "tests/test_hostile.py::test_hostile_case_in_its_own_process"
ELSEWHERE = {
    "range-sim-T-1e300": _REFUSES,
    "range-sim-dt-1e-300": _REFUSES,
    "range-sim-delay-1e9": _REFUSES,
    "range-sweep-T-1e12": _REFUSES,
    "range-tune-batch-1e9": _REFUSES,
    "out-bench-proc": _REFUSES,
    "store-concurrent-resume": "tests/io/test_store.py::test_a_second_writer_is_refused_while_the_first_runs",
    "one-tune-tau-w-max": "tests/cli/test_cli.py::test_tune_tau_w_max_clips_the_wheel_torque",
    "one-tune-tau-p-max": _TUNE_FLAGS,
    "one-tune-limit-tau-w": _TUNE_FLAGS,
    "one-tune-saturate-clip-wins": _TUNE_FLAGS,
    # The audit's own cases, one per reason for a process, run by the suite as they are.
    "store-concurrent-overwrite": _OWN_PROCESS,
    "range-sim-T-1e12": _OWN_PROCESS,
    "range-sweep-four-axes-65536": _OWN_PROCESS,
    "range-sweep-host-devices-huge": _OWN_PROCESS,
}
"""Audit case id -> the test (`path::function`) that keeps its defect fixed."""


REGRESSIONS = frozenset(
    p.id
    for table in (REFUSED, TUNE_FOLDER, DAMAGED_JOB_JSON, TUNE_LIMITS, GAINS_TAKEN)
    for p in table
)
"""The audit case ids this module's tests are named by."""
