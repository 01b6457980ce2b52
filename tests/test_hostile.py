"""The hostile-user audit's catalogue (tools/hostile_audit.py) as regression tests.

Every case the harness can run in this process (`Case.process` is None: the CLI through
`jaxchair.cli.main`, an API snippet through `exec`) is one test, named by its case id, that
passes when the harness judges the outcome correct (ok-refused, ok-failed, ok-accepted):
the refusals in the quick loop (milliseconds each), the cases that compute under `slow`,
and the `COSTLY` ones (a tuning each) only with HOSTILE_AUDIT=all. The cases that need a
process of their own (background writers, timeouts, sizes guarded by the RSS watchdog,
backend start-up) are run by the script; one per reason runs here, under `slow`. Every
case the suite does not run itself has its defect kept by a regression test named by its
case id (`tests/regressions/`) or by another test file (`ELSEWHERE` there): a test here
checks that none is left out. The fixtures the harness builds once per audit (tiny
sweeps, a boundary run, damaged NetCDF files) are built once per module (per xdist
worker), on first use.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import pytest

from .regressions import test_hostile_findings as findings
from .regressions._harness import load_audit

pytestmark = pytest.mark.cli

audit = load_audit()
ROOT = Path(__file__).resolve().parents[1]

CASES = audit.build_cases()
# HOSTILE_AUDIT=all runs every case here: the costly ones and every process-needing one.
ALL = os.environ.get("HOSTILE_AUDIT", "").lower() == "all"
# In-process cases that run a tuning (tens of CPU seconds each, 183 s together, measured
# with `tools/hostile_audit.py --in-process`: the records' total_cpu_seconds), or need a
# tuning run's folder as their fixture (29 s to build), or reproduce (9 s): more than the
# suite's budget holds. The script runs them (and the tests, with HOSTILE_AUDIT=all).
COSTLY = frozenset(
    """
    one-tune-limit-tau-w one-tune-saturate-clip-wins one-tune-saturate-limits one-tune-tau-p-max
    one-tune-tau-w-max range-tune-tau-w-max-zero store-jobjson-deep-overwrite
    store-jobjson-empty-overwrite store-jobjson-garbage-overwrite store-jobjson-list-overwrite
    store-boundary-into-tune-folder store-sweep-into-tune-folder store-tune-again-no-overwrite
    out-plot-tune-folder one-reproduce-gains-qsmc
    """.split()
)
IN_PROCESS = [c for c in CASES if c.process is None and (ALL or c.id not in COSTLY)]
NEEDS_PROCESS = [c for c in CASES if c.process is not None]


def _computes(case) -> bool:
    """A case that runs to the end (a valid input) or starts from a fixture folder compiles
    and computes, about a second or more: `slow`. Refusals of bad input take milliseconds."""
    return "accept" in case.expect or audit.fixture_of(case) is not None


# One process-needing case per reason, the cheapest of each (refused at once, 2-6 s with
# the interpreter's start); the rest run with `python tools/hostile_audit.py`.
PROCESS_SAMPLE = {
    "timing": "store-concurrent-overwrite",
    "timeout": "range-sim-T-1e12",
    "memory": "range-sweep-four-axes-65536",
    "backend": "range-sweep-host-devices-huge",
}


@pytest.fixture(scope="module")
def harness():
    """One harness for the module: its fixtures are built once, on first use."""
    h = audit.Harness(
        sys.executable, timeout=90, mem_limit_mb=4096, keep=False, cache=True, in_process=True
    )
    yield h
    h.close()


def _judge(harness, case) -> None:
    record = harness.run_case(case)
    assert record["outcome"] in audit.OK, (
        f"{case.id}: {record['outcome']}: {record.get('evidence')}\n"
        f"command: {case.command}\nnotes: {record.get('notes')}\n"
        f"stderr: {record.get('stderr_tail', '')[-1500:]}"
    )


def test_the_catalogue_is_consistent():
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids)), "duplicate case ids"
    assert audit.EXTENDED <= set(ids), sorted(audit.EXTENDED - set(ids))
    assert set(audit.PROCESS_CASES) <= set(ids), sorted(set(audit.PROCESS_CASES) - set(ids))
    costly = {c.id: c.process for c in CASES if c.id in COSTLY}
    assert set(costly) == COSTLY and not any(costly.values()), costly
    assert {c.process for c in NEEDS_PROCESS} == set(PROCESS_SAMPLE) <= set(audit.PROCESS_REASONS)
    for reason, case_id in PROCESS_SAMPLE.items():
        assert next(c for c in CASES if c.id == case_id).process == reason


def test_every_case_the_suite_does_not_run_has_a_regression_test():
    """A case run only by the script (a process of its own, or COSTLY) keeps its defect in
    CI through a test named by its id in tests/regressions/, or through the test ELSEWHERE
    names (which must exist). A new such case needs one of the two."""
    sampled = set(PROCESS_SAMPLE.values())
    script_only = COSTLY | ({c.id for c in NEEDS_PROCESS} - sampled)
    missing = sorted(script_only - findings.REGRESSIONS - set(findings.ELSEWHERE))
    assert not missing, f"audit cases with no regression test in the suite: {missing}"
    ids = {c.id for c in CASES}
    stale = sorted((findings.REGRESSIONS | set(findings.ELSEWHERE)) - ids)
    assert not stale, f"regression tests named after no audit case: {stale}"
    for case_id, where in findings.ELSEWHERE.items():
        path, name = where.split("::")
        text = (ROOT / path).read_text(encoding="utf-8")
        assert re.search(rf"^def {name}\(", text, re.M), f"{case_id}: no {where}"


def test_a_case_that_needs_a_process_says_why():
    derived = {
        "timing": audit.Case("a", "store", "", argv=["--help"], serial=True),
        "timeout": audit.Case("b", "ranges", "", argv=["--help"], warn_within=10),
        "environment": audit.Case("c", "ranges", "", argv=["--help"], env={"XLA_FLAGS": "x"}),
        None: audit.Case("d", "ranges", "", argv=["--help"], env={"JAXCHAIR_DEBUG": "1"}),
    }
    for reason, case in derived.items():
        assert case.process == reason, case
    with pytest.raises(ValueError, match="unknown process reason"):
        audit.Case("e", "ranges", "", argv=["--help"], process="because")


@pytest.mark.parametrize(
    "case",
    [pytest.param(c, id=c.id, marks=[pytest.mark.slow] * _computes(c)) for c in IN_PROCESS],
)
def test_hostile_case_in_process(harness, case):
    _judge(harness, case)


@pytest.mark.slow
@pytest.mark.parametrize(
    "case",
    [c for c in NEEDS_PROCESS if ALL or c.id in PROCESS_SAMPLE.values()],
    ids=lambda c: f"{c.process}:{c.id}",
)
def test_hostile_case_in_its_own_process(harness, case):
    _judge(harness, case)


def test_the_in_process_runner_behaves_like_a_process(tmp_path, monkeypatch):
    monkeypatch.setenv("HOSTILE_KEEP", "1")
    here = Path.cwd()

    def call():
        print("out")
        print("err", file=sys.stderr)
        assert Path.cwd() == tmp_path and sys.stdin.read() == ""
        assert "HOSTILE_KEEP" not in os.environ and os.environ["HOSTILE_NEW"] == "x"
        os.environ["HOSTILE_LEAK"] = "1"
        import warnings

        warnings.warn("once", UserWarning, stacklevel=1)
        raise SystemExit(3)

    res = audit.run_in_process(call, tmp_path, {"HOSTILE_KEEP": None, "HOSTILE_NEW": "x"})
    assert (res.rc, res.stdout) == (3, "out\n")
    assert res.stderr.startswith("err\n") and "UserWarning: once" in res.stderr
    assert Path.cwd() == here and os.environ["HOSTILE_KEEP"] == "1"
    assert "HOSTILE_NEW" not in os.environ and "HOSTILE_LEAK" not in os.environ
    crashed = audit.run_in_process(lambda: 1 / 0, tmp_path)
    assert crashed.rc == 1 and audit.TRACEBACK in crashed.stderr
    assert audit.run_in_process(lambda: None, tmp_path).rc == 0


@pytest.mark.slow
def test_in_process_and_subprocess_judge_alike(tmp_path):
    """The in-process runner's verdicts are the subprocess's: a refusal, a failure while
    writing, an accepted run (same outcome, exit status and count of stderr lines)."""
    ids = ("range-sim-T-nan", "out-sim-json-proc", "range-sim-valid-control")
    procs = audit.Harness(sys.executable, 90, 4096, keep=False, cache=True, in_process=False)
    here = audit.Harness(sys.executable, 90, 4096, keep=False, cache=True, in_process=True)
    cases = [c for c in CASES if c.id in ids]
    assert len(cases) == len(ids)
    try:
        for case in cases:
            a, b = procs.run_case(case), here.run_case(case)
            assert (a["ran"], b["ran"]) == ("subprocess", "in-process")
            keys = ("outcome", "rc", "stderr_lines")
            assert [a[k] for k in keys] == [b[k] for k in keys], (case.id, a, b)
    finally:
        procs.close()
        here.close()
