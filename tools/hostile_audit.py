#!/usr/bin/env python3
"""Hostile-user audit harness for a jaxchair installation.

Over 600 lines because it is a catalogue: `build_cases` is data, one entry per case.

Runs a catalogue of CLI cases (`PYTHON -m jaxchair ...`) and a few Python-API snippets
against the interpreter given with --python, each in a fresh temporary working directory
(timeout per case, JAX_PLATFORMS=cpu, stdin from /dev/null, its own process group, an RSS
watchdog), and classifies every outcome:

  ok-refused        exit 2, exactly one stderr line, no traceback (API: ValueError/TypeError
                    naming the field)
  ok-failed         exit 1, exactly one error line, no traceback (a case that expects a
                    run-time failure, e.g. an unwritable output)
  ok-accepted       exit 0 and the case is legitimately valid (and its check passed)
  traceback         a Python traceback anywhere (API: any other exception type, or a JAX
                    tracer error)
  multi-line-error  refused / failed with more than one stderr line
  wrong-exit        wrong status: a mid-run failure reported as 2, a usage error as 1,
                    0 for bad input, a valid input refused
  silent-wrong      exit 0 (or a refusal) but the result is wrong or the input was silently
                    reinterpreted, as the case's check detects it
  hang/timeout      still running at the timeout (process group killed)
  oom/killed        killed by the RSS watchdog or by a signal
  harness-error     the case's own setup failed (not a verdict on jaxchair)

Usage:
  python3 tools/hostile_audit.py --python /path/to/venv/bin/python --out results.json [--jobs 2]
         [--timeout 90] [--mem-limit-mb 4096] [--only REGEX] [--class CLASS] [--list]
         [--extended] [--in-process]

With --in-process (run it with the installation's own interpreter), the cases that need no
process of their own (`Case.process` is None) run in the audit's process through
`jaxchair.cli.main` / `exec`, serially: minutes faster, as tests/test_hostile.py runs them
in CI. The others (`PROCESS_REASONS`: background writers, timeouts, memory-guarded sizes,
backend start-up, environment) always run as subprocesses; in CI, their defects (and the
costly tuning cases') are kept by regression tests named by case id in tests/regressions/
(tools/README.md says how a finding becomes one).

Writes the JSON results and prints a Markdown summary (per class: cases and counts per
outcome; then every defective case with one line of evidence). The harness itself never
raises on an odd case; every temporary directory is removed at the end (--keep keeps them).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import dataclasses
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
import traceback
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

OUTCOMES = (
    "ok-refused",
    "ok-failed",
    "ok-accepted",
    "traceback",
    "multi-line-error",
    "wrong-exit",
    "silent-wrong",
    "hang/timeout",
    "oom/killed",
    "harness-error",
)
OK = {"ok-refused", "ok-failed", "ok-accepted"}
CLASSES = (
    "store",
    "toml-types",
    "json-types",
    "ranges",
    "one-meaning",
    "python-api",
    "output-errors",
)
TRACEBACK = "Traceback (most recent call last)"
WARN_RE = r"warn|years|days|hours|will take|long run"
PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


class SetupError(Exception):
    """A case's setup could not be prepared (reported as harness-error)."""


# =========================================================================================
# Processes
# =========================================================================================


def _group_rss_mb(pgid: int) -> float:
    """Resident memory of every process in process group `pgid`, in MiB."""
    total = 0
    try:
        entries = os.listdir("/proc")
    except OSError:
        return 0.0
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as fh:
                stat = fh.read().decode("ascii", "replace")
        except OSError:
            continue
        rest = stat[stat.rfind(")") + 2 :].split()
        try:
            if int(rest[2]) == pgid:
                total += int(rest[21]) * PAGE
        except (IndexError, ValueError):
            continue
    return total / 2**20


def _kill_group(proc: subprocess.Popen) -> None:
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError, OSError):
            pass
        try:
            proc.wait(timeout=3 if sig == signal.SIGTERM else 10)
            if sig == signal.SIGTERM:
                # the leader is gone; still kill anything left in its group
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except OSError:
                    pass
            return
        except subprocess.TimeoutExpired:
            continue


@dataclasses.dataclass
class ProcResult:
    rc: int | None = None
    stdout: str = ""
    stderr: str = ""
    seconds: float = 0.0
    timed_out: bool = False
    mem_killed: bool = False
    peak_rss_mb: float = 0.0
    error: str | None = None
    snapshot: str | None = None  # stderr as it was `snapshot_at` seconds in
    cpu_seconds: float | None = None  # in-process runs: this process's CPU time (all threads)


def run_process(
    argv: list[str],
    cwd: Path,
    env: dict[str, str],
    timeout: float,
    mem_limit_mb: float,
    log_dir: Path,
    tag: str = "run",
    snapshot_at: float | None = None,
) -> ProcResult:
    """Run `argv` in its own session; kill its process group on timeout or RSS overrun."""
    res = ProcResult()
    log_dir.mkdir(parents=True, exist_ok=True)
    out_path, err_path = log_dir / f"{tag}.stdout", log_dir / f"{tag}.stderr"
    start = time.monotonic()
    try:
        with open(out_path, "wb") as fo, open(err_path, "wb") as fe:
            try:
                proc = subprocess.Popen(
                    argv,
                    cwd=cwd,
                    env=env,
                    stdin=subprocess.DEVNULL,
                    stdout=fo,
                    stderr=fe,
                    start_new_session=True,
                )
            except OSError as exc:
                res.error = f"cannot start: {exc}"
                return res
            next_rss = 0.0
            try:
                while True:
                    rc = proc.poll()
                    if rc is not None:
                        res.rc = rc
                        break
                    elapsed = time.monotonic() - start
                    if elapsed > timeout:
                        res.timed_out = True
                        _kill_group(proc)
                        res.rc = proc.poll()
                        break
                    if snapshot_at is not None and res.snapshot is None and elapsed >= snapshot_at:
                        res.snapshot = _read_text(err_path)
                    if elapsed >= next_rss:
                        rss = _group_rss_mb(proc.pid)
                        res.peak_rss_mb = max(res.peak_rss_mb, rss)
                        if rss > mem_limit_mb:
                            res.mem_killed = True
                            _kill_group(proc)
                            res.rc = proc.poll()
                            break
                        next_rss = elapsed + 0.25
                    time.sleep(0.05)
            finally:
                if proc.poll() is None:
                    _kill_group(proc)
                else:  # leftovers of the group (children) go too
                    try:
                        os.killpg(proc.pid, signal.SIGKILL)
                    except OSError:
                        pass
    except Exception as exc:  # noqa: BLE001 - the harness must not crash
        res.error = f"harness: {exc!r}"
    res.seconds = time.monotonic() - start
    res.stdout = _read_text(out_path)
    res.stderr = _read_text(err_path)
    return res


def _exit_code(exc: SystemExit) -> int:
    """The status a process would exit with on `exc` (a message goes to stderr: 1)."""
    if exc.code is None:
        return 0
    if isinstance(exc.code, int):
        return exc.code
    print(exc.code, file=sys.stderr)
    return 1


# What `python` (no -W, not in development mode) starts with: once per place, library
# deprecations silent.
_DEFAULT_WARNING_FILTERS = (
    ("default", DeprecationWarning, "__main__"),
    ("ignore", DeprecationWarning, ""),
    ("ignore", PendingDeprecationWarning, ""),
    ("ignore", ImportWarning, ""),
    ("ignore", ResourceWarning, ""),
    ("default", Warning, ""),
)


def _show_warning(message, category, filename, lineno, file=None, line=None):  # noqa: ARG001
    # The interpreter's default, bound to the current (captured) stderr: a warning is a
    # stderr line as it would be in a process (pytest otherwise records it out of sight).
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def run_in_process(
    call: Callable[[], int | None], cwd: Path, env: dict[str, str | None] | None = None
) -> ProcResult:
    """Run `call()` here as a process would run it: in `cwd`, with `env`'s changes in
    os.environ, stdin at /dev/null, stdout and stderr captured, warnings filtered and
    printed as a fresh interpreter would (once per place), a SystemExit taken as the exit status and an uncaught exception printed as a
    traceback with status 1. Serial only: the working directory and streams are global.

    Arguments:
    - `call`: what the process would run (e.g. `lambda: jaxchair.cli.main(argv)`); its
      return value is the exit status (None: 0).
    - `cwd`: the working directory for the call; the previous one is restored.
    - `env`: environment changes for the call (None unsets); os.environ is restored.
    """
    res = ProcResult()
    out = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", write_through=True)
    err = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", write_through=True)
    saved_env, saved_cwd, saved_stdin = dict(os.environ), os.getcwd(), sys.stdin
    start, cpu_start = time.monotonic(), time.process_time()
    try:
        for name, value in (env or {}).items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
        os.chdir(cwd)
        with (
            open(os.devnull, encoding="utf-8") as devnull,
            contextlib.redirect_stdout(out),
            contextlib.redirect_stderr(err),
            warnings.catch_warnings(),
        ):
            sys.stdin = devnull
            warnings.resetwarnings()  # the interpreter's own filters, as a fresh process has
            for action, category, module in _DEFAULT_WARNING_FILTERS:
                warnings.filterwarnings(action, category=category, module=module, append=True)
            warnings.showwarning = _show_warning
            try:
                rc = call()
                res.rc = 0 if rc is None else int(rc)
            except SystemExit as exc:
                res.rc = _exit_code(exc)
            except Exception:  # noqa: BLE001 - what the interpreter does with it
                traceback.print_exc()
                res.rc = 1
    except Exception as exc:  # noqa: BLE001 - the harness must not crash
        res.error = f"harness: {exc!r}"
    finally:
        sys.stdin = saved_stdin
        os.chdir(saved_cwd)
        for name in set(os.environ) - set(saved_env):  # only what changed: threads read it
            del os.environ[name]
        for name, value in saved_env.items():
            if os.environ.get(name) != value:
                os.environ[name] = value
    res.seconds = time.monotonic() - start
    res.cpu_seconds = time.process_time() - cpu_start
    res.stdout = out.buffer.getvalue().decode("utf-8", "replace")
    res.stderr = err.buffer.getvalue().decode("utf-8", "replace")
    return res


def run_cli_in_process(argv: list[str], cwd: Path, env: dict[str, str | None] | None = None):
    """`jaxchair ARGV` in this process (`run_in_process` of `jaxchair.cli.main`)."""
    from jaxchair.cli import main as cli_main

    return run_in_process(lambda: cli_main(list(argv)), cwd, env)


def run_code_in_process(
    code: str, args: list[str], cwd: Path, env: dict[str, str | None] | None = None
) -> ProcResult:
    """`python -c CODE ARGS...` in this process: a fresh namespace, sys.argv set."""
    saved_argv = sys.argv

    def call() -> None:
        sys.argv = ["-c", *args]
        try:
            exec(compile(code, "<string>", "exec"), {"__name__": "__main__"})
        finally:
            sys.argv = saved_argv

    return run_in_process(call, cwd, env)


def _read_text(path: Path, limit: int = 2_000_000) -> str:
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit)
        return data.decode("utf-8", "replace")
    except OSError:
        return ""


# =========================================================================================
# Cases and their context
# =========================================================================================


@dataclasses.dataclass
class Case:
    id: str
    cls: str
    desc: str
    argv: list[str] | None = None  # after `PYTHON -m jaxchair`
    py: str | None = None  # Python-API snippet (sets RESULT on success)
    expect: tuple[str, ...] = ("refuse",)  # acceptable: refuse / fail / accept
    files: dict[str, str | bytes] = dataclasses.field(default_factory=dict)
    setup: Callable[[Ctx], None] | None = None
    check: Callable[[Ctx, Run], Any] | None = None
    fields: tuple[str, ...] = ()  # API: words the error message must contain (one of)
    msg_re: str | None = None  # a refusal's message should match this (else noted)
    timeout: float | None = None
    serial: bool = False  # run alone (timing-sensitive)
    on_timeout: str | None = None  # a timeout means this silent-wrong evidence instead
    msg_strict: str | None = None  # a refusal not matching msg_re is this wrong-exit evidence
    warn_within: float | None = (
        None  # a run still going at the timeout is fine if it warned this soon
    )
    env: dict[str, str | None] = dataclasses.field(default_factory=dict)  # None: unset
    # Why the case needs a process of its own (a key of PROCESS_REASONS), or None: it can
    # run in the harness's process (`Harness(in_process=True)`). Derived in __post_init__
    # from what the case does; PROCESS_CASES adds the cases a watchdog must guard.
    process: str | None = None

    def __post_init__(self) -> None:
        if self.process is None:
            self.process = _process_reason(self)
        if self.process is not None and self.process not in PROCESS_REASONS:
            raise ValueError(f"case {self.id}: unknown process reason {self.process!r}")

    @property
    def command(self) -> str:
        if self.argv is not None:
            return "jaxchair " + " ".join(_shell_quote(a) for a in self.argv)
        return self.py or ""


PROCESS_REASONS = {
    "timing": "runs alone beside a background writer it spawns (a concurrency case)",
    "timeout": "judged by what it does before a timeout (a run that may never end)",
    "memory": "refused only by a size check: were that check lost, the run would exhaust "
    "a test process's memory, so it runs under the RSS watchdog",
    "backend": "what it tests is read when JAX's backend or runtime starts (XLA_FLAGS, "
    "jax.distributed), which has happened in a process that already computed",
    "environment": "sets an environment variable read at import or by the interpreter",
}
"""Why a case needs its own process; every other case can run in the harness's process."""

# Read at import or by the interpreter: a case setting one needs a fresh process.
_IMPORT_ENV = ("PYTHON", "JAX_", "XLA_", "MPLBACKEND", "LC_", "LANG")

PROCESS_CASES = {
    # Sizes and horizons refused by a check on the counts (a lost check allocates it all).
    **dict.fromkeys(
        """
        range-sim-T-1e300 range-sim-dt-1e-300 range-sim-delay-1e9 range-sim-delay-huge-int
        range-sim-control-every-huge range-sweep-T-1e300 range-sweep-dt-1e-300
        range-sweep-delay-1e9 range-sweep-samples-1e12 range-sweep-four-axes-65536
        range-sweep-three-axes-10000 range-boundary-T-1e300 range-tune-heldout-huge
        range-tune-train-T-1e300 range-tune-delay-1e9 range-tune-batch-1e9
        range-reproduce-T-1e300
        """.split(),
        "memory",
    ),
    "range-sweep-host-devices-huge": "backend",  # --host-devices sets XLA_FLAGS
    "range-sweep-process-id": "backend",  # --coordinator starts jax.distributed
}
"""Cases that need a process for a reason their fields do not show (id -> reason)."""


def _process_reason(case: Case) -> str | None:
    """Why `case` needs its own process, from what it does (None: it does not)."""
    if case.id in PROCESS_CASES:
        return PROCESS_CASES[case.id]
    if case.serial:
        return "timing"
    if case.warn_within is not None or case.on_timeout or case.timeout:
        return "timeout"
    if any(name.startswith(_IMPORT_ENV) for name in case.env):
        return "environment"
    return None


def _shell_quote(text: str) -> str:
    if text and re.fullmatch(r"[A-Za-z0-9_./:=,+@%-]+", text):
        return text
    return "'" + text.replace("'", "'\\''") + "'"


@dataclasses.dataclass
class Run:
    """What a case's check sees."""

    rc: int | None
    stdout: str
    stderr: str
    lines: list[str]
    seconds: float
    api: dict | None = None


class Ctx:
    """A case's working directory and helpers (all paths relative to it)."""

    def __init__(self, harness: Harness, case: Case, root: Path) -> None:
        self.h = harness
        self.case = case
        self.root = root
        self.dir = root / "work"
        self.logs = root / "logs"
        self.dir.mkdir(parents=True)
        self.logs.mkdir()
        self.background: list[subprocess.Popen] = []
        self._n = 0

    # -- files --------------------------------------------------------------------------
    def p(self, rel: str | Path) -> Path:
        return self.dir / rel

    def write(self, rel: str, content: str | bytes) -> Path:
        path = self.p(rel)
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
        return path

    def read_json(self, rel: str) -> Any:
        return json.loads(self.p(rel).read_text(encoding="utf-8"))

    def fixture(self, name: str, dest: str) -> Path:
        """Copy fixture `name` (a folder built once per audit) to `dest`."""
        src = self.h.fixtures.get(name)
        target = self.p(dest)
        shutil.copytree(src, target, symlinks=True)
        return target

    # -- processes ----------------------------------------------------------------------
    def cli(self, argv: list[str], timeout: float = 120, ok: bool = True) -> ProcResult:
        """Run the CLI synchronously (setup / checks); SetupError if `ok` and it fails."""
        self._n += 1
        if self.h.in_process:
            res = run_cli_in_process(argv, self.dir)
        else:
            res = run_process(
                [self.h.python, "-m", "jaxchair", *argv],
                self.dir,
                self.h.env,
                timeout,
                self.h.mem_limit_mb,
                self.logs,
                f"setup{self._n}",
            )
        if ok and res.rc != 0:
            last = (res.stderr.strip().splitlines() or [res.error or "?"])[-1]
            raise SetupError(f"setup command failed (rc {res.rc}): {' '.join(argv)}: {last}")
        return res

    def py(self, code: str, *args: str, timeout: float = 120) -> ProcResult:
        """Run Python code with the target interpreter in the case's folder."""
        self._n += 1
        if self.h.in_process:
            return run_code_in_process(code, list(args), self.dir)
        return run_process(
            [self.h.python, "-c", code, *args],
            self.dir,
            self.h.env,
            timeout,
            self.h.mem_limit_mb,
            self.logs,
            f"py{self._n}",
        )

    def py_json(self, code: str, *args: str) -> Any:
        res = self.py(code, *args)
        if res.rc != 0:
            raise SetupError(f"helper failed: {(res.stderr.strip().splitlines() or ['?'])[-1]}")
        return json.loads(res.stdout.strip().splitlines()[-1])

    def spawn(self, argv: list[str]) -> subprocess.Popen:
        """Start the CLI in the background (killed at cleanup)."""
        self._n += 1
        fo = open(self.logs / f"bg{self._n}.stdout", "wb")
        fe = open(self.logs / f"bg{self._n}.stderr", "wb")
        proc = subprocess.Popen(
            [self.h.python, "-m", "jaxchair", *argv],
            cwd=self.dir,
            env=self.h.env,
            stdin=subprocess.DEVNULL,
            stdout=fo,
            stderr=fe,
            start_new_session=True,
        )
        fo.close()
        fe.close()
        self.background.append(proc)
        return proc

    def nc_hash(self, rel: str) -> dict[str, str] | None:
        """Per-variable hashes of a NetCDF dataset (None if it cannot be read)."""
        if not self.p(rel).is_file():
            return None
        res = self.py(NC_HASH, str(self.p(rel)))
        if res.rc != 0:
            return None
        try:
            return json.loads(res.stdout.strip().splitlines()[-1])
        except (ValueError, IndexError):
            return None

    def cleanup(self) -> None:
        for proc in self.background:
            if proc.poll() is None:
                _kill_group(proc)
            else:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except OSError:
                    pass


NC_HASH = r"""
import sys, json
import numpy as np, xarray as xr
with xr.open_dataset(sys.argv[1], engine="netcdf4") as ds:
    ds = ds.load()
out = {}
for k in sorted(list(ds.data_vars) + list(ds.coords)):
    a = np.asarray(ds[k].values)
    if a.dtype.kind in "biuf":
        out[str(k)] = [list(a.shape), [float(v) for v in a.astype(float).ravel()]]
    else:
        out[str(k)] = [list(a.shape), [str(v) for v in a.ravel()]]
print(json.dumps(out))
"""


def _close(a: Any, b: Any) -> bool:
    """Same shape and values (floats to 1e-9 relative, NaN equal to NaN)."""
    if not (isinstance(a, list) and isinstance(b, list) and len(a) == 2 and len(b) == 2):
        return a == b
    if a[0] != b[0] or len(a[1]) != len(b[1]):
        return False
    for x, y in zip(a[1], b[1], strict=True):
        if isinstance(x, float) and isinstance(y, float):
            if x != x and y != y:
                continue
            if not abs(x - y) <= 1e-12 + 1e-9 * max(abs(x), abs(y)):
                return False
        elif x != y:
            return False
    return True


API_RUNNER = r"""
import json, sys, traceback
out_path, src_path = sys.argv[1], sys.argv[2]
src = open(src_path, encoding="utf-8").read()
g = {"__name__": "__audit__"}
try:
    exec(compile(src, "case.py", "exec"), g)
    r = g.get("RESULT")
    try:
        rj = json.loads(json.dumps(r, default=repr))
    except Exception:
        rj = repr(r)
    res = {"status": "ok", "result": rj, "repr": repr(r)[:3000]}
except BaseException as e:
    res = {
        "status": "raised",
        "type": type(e).__name__,
        "module": type(e).__module__,
        "mro": [c.__name__ for c in type(e).__mro__],
        "message": str(e)[:4000],
        "tb": traceback.format_exc()[-6000:],
    }
with open(out_path, "w", encoding="utf-8") as fh:
    json.dump(res, fh)
"""

API_PREAMBLE = """\
import math
import numpy as np
import jax
jax.config.update("jax_enable_x64", True)
import jaxchair as jc
from jaxchair import *
from jaxchair.sim import metrics_to_python
from jaxchair.studies.tune import TuneJob
"""


# =========================================================================================
# Fixtures: built once per audit, copied into the cases that need them
# =========================================================================================

SWEEP_A = ["sweep", "--theta-b0", "0:0.2:3", "--T", "0.02", "--quiet"]
SWEEP_B = ["sweep", "--theta-b0", "0.3:0.5:3", "--T", "0.02", "--quiet"]
TUNE_TINY = [
    "tune", "--steps", "1", "--batch", "2", "--validation", "2", "--eval-every", "1",
    "--T", "0.02", "--baseline", "none", "--heldout", "none", "--quiet",
]  # fmt: skip
BOUNDARY_TINY = [
    "boundary", "--controllers", "qsmc", "--theta-b0", "0:0.2:3", "--delta-m-b", "-30:40:3",
    "--search", "delta_m_b", "--tol", "20", "--T", "0.02", "--quiet",
]  # fmt: skip


def _fx_sweep(args: list[str]) -> Callable[[Ctx], None]:
    def build(ctx: Ctx) -> None:
        ctx.cli([*args, "--out", "o"])
        h = ctx.nc_hash("o/sweep.nc")
        if not h:
            raise SetupError("fixture dataset unreadable")
        ctx.p("hash.json").write_text(json.dumps(h))

    return build


def _fx_tune(ctx: Ctx) -> None:
    ctx.cli([*TUNE_TINY, "--out", "o"])


def _fx_boundary(ctx: Ctx) -> None:
    ctx.cli([*BOUNDARY_TINY, "--out", "o"])


def _fx_ncfiles(ctx: Ctx) -> None:
    ctx.fixture("sweepA", "src")
    src = ctx.p("src/sweep.nc")
    data = src.read_bytes()
    out = ctx.p("o")
    out.mkdir()
    (out / "garbage.nc").write_bytes(b"this is not netcdf at all\n" * 40)
    (out / "truncated.nc").write_bytes(data[: len(data) // 2])
    (out / "empty.nc").write_bytes(b"")
    code = r"""
import sys, json, numpy as np, xarray as xr
src, out = sys.argv[1], sys.argv[2]
xr.Dataset({"x": ("t", np.arange(3.0))}, attrs={"title": "not a sweep"}).to_netcdf(
    out + "/foreign.nc", engine="netcdf4")
with xr.open_dataset(src, engine="netcdf4") as ds:
    ds = ds.load()
ds.drop_vars("balanced").to_netcdf(out + "/missing_var.nc", engine="netcdf4")
bad = ds.copy(); bad.attrs["spec"] = "{not json"
bad.to_netcdf(out + "/bad_spec.nc", engine="netcdf4")
odd = ds.copy(); odd.attrs["spec"] = json.dumps({"grid": [{"name": "omega_d", "start": 0,
    "stop": 1, "count": 3}], "controllers": ["qsmc"]})
odd.to_netcdf(out + "/spec_mismatch.nc", engine="netcdf4")
print("{}")
"""
    ctx.py_json(code, str(src), str(out))
    shutil.rmtree(ctx.p("src"))


FIXTURES: dict[str, Callable[[Ctx], None]] = {
    "sweepA": _fx_sweep(SWEEP_A),
    "sweepB": _fx_sweep(SWEEP_B),
    "tune": _fx_tune,
    "boundary": _fx_boundary,
    "ncfiles": _fx_ncfiles,
}


class Fixtures:
    def __init__(self, harness: Harness) -> None:
        self.h = harness
        self.root = harness.root / "fixtures"
        self.root.mkdir()
        self.locks = {name: threading.Lock() for name in FIXTURES}
        self.built: dict[str, Path | SetupError] = {}

    def get(self, name: str) -> Path:
        if name not in FIXTURES:
            raise SetupError(f"unknown fixture {name!r}")
        with self.locks[name]:
            if name not in self.built:
                case = Case(id=f"fixture-{name}", cls="fixture", desc="")
                ctx = Ctx(self.h, case, self.root / name)
                try:
                    FIXTURES[name](ctx)
                    self.built[name] = ctx.p("o")
                except Exception as exc:  # noqa: BLE001
                    self.built[name] = SetupError(f"fixture {name}: {exc}")
                finally:
                    ctx.cleanup()
            got = self.built[name]
        if isinstance(got, SetupError):
            raise got
        return got


class _FirstFixture(Exception):
    pass


class _DryCtx:
    """A stand-in Ctx that stops a setup at its first step, noting a fixture it copies."""

    def fixture(self, name: str, dest: str) -> Path:
        raise _FirstFixture(name)

    def __getattr__(self, name: str) -> Any:
        raise SetupError(name)


def fixture_of(case: Case) -> str | None:
    """The fixture `case`'s setup starts from (FIXTURES' key), or None: without running it."""
    if case.setup is None:
        return None
    try:
        case.setup(_DryCtx())  # type: ignore[arg-type]
    except _FirstFixture as first:
        return str(first)
    except Exception:  # noqa: BLE001 - any other first step: no fixture first
        return None
    return None


# =========================================================================================
# Classification
# =========================================================================================

_LOG_LINE = re.compile(r"^\[\s*\d+(\.\d+)? s\]|^\s*\d+%\||scenario/s|it/s\]|step/s\]|^wrote ")


def _error_lines(lines: list[str]) -> list[str]:
    return [ln for ln in lines if not _LOG_LINE.search(ln)]


def _last(lines: list[str], text: str = "") -> str:
    for ln in reversed(lines):
        if ln.strip():
            return ln.strip()[:300]
    return text[:300]


def classify_cli(case: Case, res: ProcResult) -> tuple[str, str]:
    lines = [ln for ln in res.stderr.replace("\r", "\n").splitlines() if ln.strip()]
    last = _last(lines)
    if res.error:
        return "harness-error", res.error
    if res.timed_out:
        return (
            "hang/timeout",
            f"still running after {res.seconds:.0f} s; last stderr: {last or '-'}",
        )
    if res.mem_killed:
        return (
            "oom/killed",
            f"RSS {res.peak_rss_mb:.0f} MiB over the limit after {res.seconds:.0f} s",
        )
    if res.rc is not None and res.rc < 0:
        return "oom/killed", f"killed by signal {-res.rc}; last stderr: {last or '-'}"
    if TRACEBACK in res.stderr or TRACEBACK in res.stdout:
        exc = next(
            (
                ln.strip()
                for ln in reversed(lines)
                if re.match(r"^[A-Za-z_.]*(Error|Exception|Exit|Interrupt)\b", ln.strip())
            ),
            last,
        )
        return "traceback", f"exit {res.rc}: {exc[:300]}"
    rc = res.rc
    if rc == 0:
        if "accept" in case.expect:
            return "ok-accepted", "exit 0"
        return (
            "wrong-exit",
            f"exit 0 for bad input; stdout: {_last(res.stdout.splitlines()) or '-'}",
        )
    if rc == 2:
        if "refuse" in case.expect:
            if len(lines) == 1:
                return "ok-refused", last
            return "multi-line-error", f"exit 2 with {len(lines)} stderr lines; last: {last}"
        if "fail" in case.expect:
            return "wrong-exit", f"run-time failure reported as a usage error (exit 2): {last}"
        return "wrong-exit", f"valid input refused (exit 2): {last}"
    if rc == 1:
        if "fail" in case.expect:
            errs = _error_lines(lines)
            if len(errs) == 1:
                return "ok-failed", errs[0][:300]
            return "multi-line-error", f"exit 1 with {len(errs)} error lines; last: {last}"
        if "refuse" in case.expect:
            return "wrong-exit", f"usage error reported with exit 1: {last}"
        return "wrong-exit", f"valid input failed (exit 1): {last}"
    return "wrong-exit", f"exit {rc}: {last}"


_JAX_TRACER = re.compile(r"Tracer|Concretization|TracerBoolConversion|UnexpectedTracer")


def classify_api(case: Case, res: ProcResult, api: dict | None) -> tuple[str, str]:
    if res.error:
        return "harness-error", res.error
    if res.timed_out:
        return "hang/timeout", f"still running after {res.seconds:.0f} s"
    if res.mem_killed:
        return "oom/killed", f"RSS {res.peak_rss_mb:.0f} MiB over the limit"
    if res.rc is not None and res.rc < 0:
        return "oom/killed", f"killed by signal {-res.rc}"
    if api is None:
        return "traceback", f"runner exit {res.rc}: {_last(res.stderr.splitlines())}"
    if api["status"] == "raised":
        typ, msg = api["type"], " ".join(api["message"].split())
        where = f"{api['module']}.{typ}: {msg[:240]}"
        jaxy = api["module"].startswith(("jax", "jaxlib")) or _JAX_TRACER.search(typ + " " + msg)
        if ("ValueError" in api["mro"] or "TypeError" in api["mro"]) and not jaxy:
            named = not case.fields or any(f.lower() in msg.lower() for f in case.fields)
            if "refuse" not in case.expect:
                return "wrong-exit", f"valid input refused: {where}"
            if not named:  # an internal error leaking out, not a designed refusal
                return "traceback", f"{typ} does not name {'/'.join(case.fields)}: {msg[:240]}"
            return "ok-refused", f"{typ}: {msg[:240]}"
        return "traceback", where
    if "accept" in case.expect:
        return "ok-accepted", f"RESULT = {api.get('repr', '')[:200]}"
    return "silent-wrong", f"accepted garbage: RESULT = {api.get('repr', '')[:200]}"


# =========================================================================================
# The harness
# =========================================================================================


class Harness:
    """Runs cases, each in a fresh temporary folder, and judges them (`run_case`).

    With `in_process`, every case whose `process` is None (and every setup command and
    check) runs in this process, serially (`run_in_process`): the CLI through
    `jaxchair.cli.main`, an API snippet through `exec`. The other cases, and every case
    without `in_process`, run as subprocesses of `python` under the timeout and watchdog.
    """

    def __init__(
        self,
        python: str,
        timeout: float,
        mem_limit_mb: float,
        keep: bool,
        cache: bool,
        in_process: bool = False,
    ):
        self.python = python
        self.in_process = in_process
        self.timeout = timeout
        self.mem_limit_mb = mem_limit_mb
        self.keep = keep
        self.root = Path(tempfile.mkdtemp(prefix="jaxchair-audit-"))
        env = {
            k: v
            for k, v in os.environ.items()
            if k not in ("PYTHONPATH", "PYTHONHOME", "XLA_FLAGS", "VIRTUAL_ENV")
        }
        env.update(
            JAX_PLATFORMS="cpu",
            MPLBACKEND="Agg",
            PYTHONDONTWRITEBYTECODE="1",
        )
        env.pop("JAXCHAIR_NO_CACHE", None)
        if cache:  # one compile cache for the whole audit (not the user's)
            env["JAXCHAIR_CACHE_DIR"] = str(self.root / "xla-cache")
        else:
            env["JAXCHAIR_NO_CACHE"] = "1"
        self.env = env
        self.fixtures = Fixtures(self)
        self._counter = 0
        self._lock = threading.Lock()

    def run_case(self, case: Case) -> dict[str, Any]:
        with self._lock:
            self._counter += 1
            n = self._counter
        root = self.root / "cases" / f"{n:04d}-{re.sub(r'[^A-Za-z0-9_.-]', '_', case.id)}"
        record: dict[str, Any] = {
            "id": case.id,
            "class": case.cls,
            "description": case.desc,
            "command": case.command,
            "expect": "|".join(case.expect),
            "process": case.process,
        }
        if self.keep:
            record["folder"] = str(root)
        ctx = None
        start, cpu_start = time.monotonic(), time.process_time()
        try:
            ctx = Ctx(self, case, root)
            for rel, content in case.files.items():
                ctx.write(rel, content)
            if case.setup is not None:
                case.setup(ctx)
            timeout = case.timeout or self.timeout
            here = self.in_process and case.process is None
            record["ran"] = "in-process" if here else "subprocess"
            env = {k: v for k, v in {**self.env, **case.env}.items() if v is not None}
            api = None
            if case.py is not None:
                ctx.write("case.py", API_PREAMBLE + textwrap.dedent(case.py))
                (ctx.root / "runner.py").write_text(API_RUNNER, encoding="utf-8")
                if here:
                    res = run_code_in_process(
                        API_RUNNER, [str(ctx.root / "api.json"), "case.py"], ctx.dir, case.env
                    )
                else:
                    res = run_process(
                        [self.python, str(ctx.root / "runner.py"), str(ctx.root / "api.json"), "case.py"],
                        ctx.dir, env, timeout, self.mem_limit_mb, ctx.logs, "case",
                    )  # fmt: skip
                try:
                    api = json.loads((ctx.root / "api.json").read_text(encoding="utf-8"))
                except (OSError, ValueError):
                    api = None
                outcome, evidence = classify_api(case, res, api)
            elif here:
                res = run_cli_in_process(case.argv, ctx.dir, case.env)
            else:
                res = run_process(
                    [self.python, "-m", "jaxchair", *case.argv],
                    ctx.dir, env, timeout, self.mem_limit_mb, ctx.logs, "case", case.warn_within,
                )  # fmt: skip
            if case.py is None:
                outcome, evidence = classify_cli(case, res)
            lines = [ln for ln in res.stderr.replace("\r", "\n").splitlines() if ln.strip()]
            notes = []
            if (
                outcome == "ok-refused"
                and case.msg_re
                and not re.search(case.msg_re, evidence, re.IGNORECASE)
            ):
                record["message_ok"] = False
                if case.msg_strict:
                    outcome, evidence = "wrong-exit", f"{case.msg_strict}: {evidence}"
                else:
                    notes.append(f"refusal message does not match /{case.msg_re}/")
            early = res.snapshot or ""
            if (
                outcome == "hang/timeout"
                and case.warn_within is not None
                and re.search(WARN_RE, early, re.I)
            ):
                line = next(ln for ln in early.splitlines() if re.search(WARN_RE, ln, re.I))
                outcome, evidence = (
                    "ok-accepted",
                    f"warned within {case.warn_within:.0f} s: {line.strip()[:200]}",
                )
            if outcome == "hang/timeout" and case.on_timeout:
                outcome, evidence = (
                    "silent-wrong",
                    f"{case.on_timeout} (still running after {res.seconds:.0f} s)",
                )
            if case.check is not None and outcome not in ("hang/timeout", "harness-error"):
                run = Run(res.rc, res.stdout, res.stderr, lines, res.seconds, api)
                try:
                    verdict = case.check(ctx, run)
                except Exception as exc:  # noqa: BLE001
                    verdict = None
                    notes.append(f"check raised {exc!r}")
                exit0_bad = outcome == "wrong-exit" and res.rc == 0 and case.py is None
                if isinstance(verdict, tuple):  # (outcome, evidence): overrides a pass
                    if outcome in OK or outcome == "multi-line-error":
                        if outcome not in OK:
                            notes.append(f"also {outcome}: {evidence}")
                        outcome, evidence = verdict
                    else:
                        notes.append(verdict[1])
                elif isinstance(verdict, str) and verdict:
                    if outcome in OK or exit0_bad:  # exit 0 and the check sees the damage
                        outcome, evidence = "silent-wrong", verdict
                    else:
                        notes.append(verdict)
            record.update(
                outcome=outcome,
                evidence=evidence,
                notes=[str(n)[:400] for n in notes],
                rc=res.rc,
                seconds=round(res.seconds, 2),
                cpu_seconds=None if res.cpu_seconds is None else round(res.cpu_seconds, 2),
                peak_rss_mb=round(res.peak_rss_mb, 1),
                stderr_lines=len(lines),
                stderr_tail=res.stderr[-3000:],
                stdout_tail=res.stdout[-1500:],
            )
            if api is not None:
                record["api"] = {k: v for k, v in api.items() if k != "tb"}
                if api.get("tb"):
                    record["api"]["tb_tail"] = api["tb"][-1500:]
        except SetupError as exc:
            record.update(outcome="harness-error", evidence=f"setup: {exc}", notes=[])
        except Exception as exc:  # noqa: BLE001 - never crash on an odd case
            record.update(
                outcome="harness-error",
                evidence=f"harness: {exc!r}",
                notes=[traceback.format_exc()[-1500:]],
            )
        finally:
            if ctx is not None:
                try:
                    ctx.cleanup()
                except Exception:  # noqa: BLE001
                    pass
            if not self.keep:
                shutil.rmtree(root, ignore_errors=True)
        # The whole case, its setup, fixtures built for it and checks included (CPU: this
        # process's, which is every in-process part's).
        record["total_seconds"] = round(time.monotonic() - start, 2)
        record["total_cpu_seconds"] = round(time.process_time() - cpu_start, 2)
        return record

    def close(self) -> None:
        if not self.keep:
            shutil.rmtree(self.root, ignore_errors=True)


# =========================================================================================
# Check helpers
# =========================================================================================


def spec_of_run(ctx: Ctx, folder: str = "o") -> dict | None:
    try:
        return ctx.read_json(f"{folder}/run.json")["spec"]
    except Exception:  # noqa: BLE001
        return None


def spec_value(key: str, bad: Callable[[Any], bool], what: str, folder: str = "o"):
    """silent-wrong if the stored spec's `key` is (still) the hostile value."""

    def check(ctx: Ctx, run: Run):
        if run.rc != 0:
            return None
        spec = spec_of_run(ctx, folder)
        if spec is None:
            return None
        value = spec
        for part in key.split("."):
            value = value.get(part) if isinstance(value, dict) else None
        if bad(value):
            return f"exit 0; stored spec {key} = {value!r}: {what}"
        return None

    return check


def same_as_fixture(folder: str, fixture: str):
    """silent-wrong if `folder/sweep.nc` differs from the clean fixture run."""

    def check(ctx: Ctx, run: Run):
        if run.rc != 0:
            return None
        want = json.loads((ctx.h.fixtures.get(fixture).parent / "hash.json").read_text())
        got = ctx.nc_hash(f"{folder}/sweep.nc")
        if got is None:
            return "exit 0 but the dataset cannot be read"
        diff = sorted(k for k in want if not _close(got.get(k), want[k]))
        if diff:
            return f"exit 0; dataset differs from a clean run in {', '.join(diff[:6])}"
        return None

    return check


def file_survives(rel: str, content: str):
    def check(ctx: Ctx, run: Run):
        path = ctx.p(rel)
        try:
            if path.read_bytes() == content.encode("utf-8"):
                return None
            return f"the user's file {rel} was replaced (exit {run.rc})"
        except OSError:
            return f"the user's file {rel} was deleted (exit {run.rc})"

    return check


def no_stray_tmp(folder: str):
    def check(ctx: Ctx, run: Run):
        stray = [p.name for p in ctx.p(folder).glob("*tmp*")] if ctx.p(folder).is_dir() else []
        if stray:
            return f"stray temporary file(s) left in {folder}/: {', '.join(stray[:3])}"
        return None

    return check


def all_checks(*checks):
    def check(ctx: Ctx, run: Run):
        for c in checks:
            v = c(ctx, run)
            if v:
                return v
        return None

    return check


def computed_then_exit2(marker: str, what: str):
    """wrong-exit if the command exited 2 after it had computed (`marker` exists)."""

    def check(ctx: Ctx, run: Run):
        if run.rc == 2 and ctx.p(marker).exists():
            return (
                "wrong-exit",
                f"exit 2 after computing ({marker} written): {what}: {_last(run.lines)}",
            )
        return None

    return check


def stdout_json_check(pred: Callable[[dict], str | None]):
    def check(ctx: Ctx, run: Run):
        if run.rc != 0:
            return None
        try:
            doc = json.loads(run.stdout)
        except ValueError:
            return "exit 0 but stdout is not the metrics JSON"
        return pred(doc)

    return check


def api_result(pred: Callable[[Any], str | None]):
    def check(ctx: Ctx, run: Run):
        if not run.api or run.api.get("status") != "ok":
            return None
        return pred(run.api.get("result"))

    return check


# =========================================================================================
# The catalogue
# =========================================================================================

# Spec documents in today's layout: the run's settings in [config] (SimConfig's fields),
# the realism options in [realism] (Realism's); the top level holds SweepSpec's own fields.
BASE_TOML = 'controllers = ["qsmc"]\n[config]\nT = 0.02\n[grid]\ntheta_b0 = [0.0, 0.2, 3]\n'
RANDOM_TABLE = (
    '[random]\nsamples = 3\ntheta_b0 = {distribution = "uniform", low = 0.0, high = 0.2}\n'
)
RANDOM_TOML = 'controllers = ["qsmc"]\n[config]\nT = 0.02\n' + RANDOM_TABLE
# The first, flat layout (T, noise_seed, motor_reaction ... at the top level, realism
# magnitudes in [fixed]): still read, moved into the tables by `upgrade_layout`.
FLAT_TOML = 'controllers = ["qsmc"]\nT = 0.02\n[grid]\ntheta_b0 = [0.0, 0.2, 3]\n'


def in_config(line: str) -> str:
    """BASE_TOML with `line` added to its [config] table."""
    return BASE_TOML.replace("[config]\nT = 0.02\n", f"[config]\nT = 0.02\n{line}\n")


def in_realism(line: str) -> str:
    """BASE_TOML with a [realism] table holding `line`."""
    return f"{BASE_TOML}[realism]\n{line}\n"


QSMC = '{"controller": "qsmc", "gains": %s}'
SPEC_RUN = ["sweep", "--spec", "s.toml", "--quiet", "--out", "o"]
SIM = ["simulate", "--T", "0.02"]
SWQ = ["sweep", "--controllers", "qsmc", "--theta-b0", "0:0.2:3", "--T", "0.02", "--quiet"]
BND = [
    "boundary", "--controllers", "qsmc", "--theta-b0", "0:0.2:3", "--delta-m-b", "-30:40:3",
    "--search", "delta_m_b", "--T", "0.02", "--quiet",
]  # fmt: skip
DEEP = 100_000
BG_T = "20000"  # the background writer of the concurrency cases: minutes of compute


EXTENDED = frozenset(
    """
    range-sim-T-nan range-sim-T-inf range-sim-T-negative range-sim-dt-negative
    range-sim-control-every-zero range-sim-theta-p-max-negative range-sim-param-r-negative
    range-sim-seed-negative range-sim-omega-d-inf range-sim-case-3 range-sim-precision-16
    range-sim-controller-unknown range-sweep-count-negative range-sweep-four-parts
    range-sweep-memory-negative range-sweep-chunk-size-zero range-sweep-host-devices-zero
    range-sweep-seed-negative range-sweep-random-bad-dist range-sweep-dup-noise
    range-sweep-process-id range-boundary-tol-negative range-tune-lr-negative
    range-tune-clip-zero range-tune-risk-softmax-0 range-tune-smooth-zero
    range-tune-baseline-batch-zero range-tune-weight-unknown range-reproduce-dt-zero
    range-sim-motor-lag-negative range-tune-popsize-one range-tune-patience-negative
    range-tune-risk-unknown range-tune-heldout-1x5 range-tune-weight-negative
    range-tune-steps-zero range-sim-T-zero range-sim-dt-zero range-sim-theta-fall-zero
    range-sim-param-unknown range-sim-noise-unknown range-sweep-count-zero range-sweep-nan-stop
    range-sweep-memory-zero range-sweep-control-every range-sweep-theta-fall-zero
    range-sweep-random-no-samples range-sweep-dup-axis range-boundary-tol-nan
    toml-motor-reaction-zero toml-motor-reaction-list toml-T-zero toml-T-array
    toml-delay-periods-true toml-precision-float16 toml-controllers-int toml-controllers-dup
    toml-controllers-table toml-random-distribution-int toml-random-no-distribution
    toml-random-normal-no-std toml-random-samples-float toml-random-seed-float
    toml-random-low-string toml-grid-stop-inf toml-grid-start-bool toml-grid-is-array
    toml-fixed-string toml-params-scalar toml-gains-c1-nested toml-gains-c1-table
    toml-gains-unknown-name toml-params-unknown toml-fixed-str toml-fixed-unknown
    toml-unknown-table toml-noise-seed-true toml-syntax-error toml-T-string
    toml-control-every-float toml-delay-periods-float toml-precision-int toml-controllers-empty
    toml-random-distribution-typo toml-random-sample-typo toml-random-samples-true
    toml-random-seed-true toml-grid-four-items toml-grid-count-true toml-grid-start-nan
    json-gain-null json-gain-object json-gain-neg-infinity json-gain-negative
    json-controller-int json-gains-null json-gains-list json-not-utf8 json-trailing-garbage
    json-gains-missing json-controller-case json-top-list json-empty json-gains-directory
    json-gain-string api-grid-not-tuple api-simulate-lqr-gains-for-qsmc api-scenario-theta-inf
    api-scenario-omega-inf api-simconfig-dt-float32 api-simconfig-T-string api-qsmc-gains-none
    api-physical-complex api-get-controller-case api-from-dict-grid-list api-grid-dict
    api-simconfig-control-every-true api-sweepspec-count-bool api-actuators-negative
    api-sensing-negative api-tunejob-heldout-short api-from-dict-not-dict api-tune-settings-bool
    store-runjson-string store-runjson-spec-null store-runjson-chunk-size-list
    store-bitflip-chunk-header store-jobjson-empty-overwrite store-resume-and-overwrite
    store-rerun-without-flags out-sim-json-proc-nope out-sim-npz-under-missing-file-parent
    out-tune-under-file out-plot-missing out-plot-empty-folder
    store-swap-hsmc-chunk-resume store-truncated-chunk-tail store-runjson-chunk-size-float
    store-runjson-spec-list store-runjson-empty store-jobjson-list-overwrite
    store-jobjson-garbage-no-overwrite store-tune-again-no-overwrite store-boundary-out-is-file
    toml-motor-reaction-int toml-theta-p-max-true toml-grid-count-float toml-grid-start-string
    toml-grid-table toml-gains-c1-string toml-gains-unswept-controller toml-gains-c1-nan
    toml-params-bool toml-fixed-bool toml-fixed-also-swept toml-fixed-nested
    toml-unknown-top-key toml-chunk-size-float toml-memory-budget-true toml-noise-seed-negative
    toml-empty toml-spec-missing toml-spec-directory toml-duplicate-axis-key json-gain-list
    json-gain-1e400-float json-gain-infinity json-gain-unknown json-no-controller
    json-wrong-controller range-sim-T-not-multiple range-sim-param-m-w-zero
    range-sim-tau-w-max-negative range-sweep-count-float range-sweep-stop-lt-start
    range-sweep-k1-negative range-sweep-tau-negative range-boundary-tol-zero range-tune-lr-zero
    range-tune-risk-cvar-2 api-qsmc-gains-string api-physical-nan out-sim-json-folder
    api-realism-from-dict-tau-nan api-realism-from-dict-lag-inf api-realism-from-dict-seed-negative
    api-realism-from-dict-plant-deltas-nan api-realism-from-dict-not-dict
    api-from-dict-config-unknown api-sweepspec-swept-and-realism
    toml-flat-noise-seed-beside-realism toml-flat-fixed-tau-negative one-tune-saturate-clip-wins
    range-tune-limit-tau-p-nan range-sim-plant-unknown range-tune-tau-w-max-range one-sim-plant-range
    range-sweep-dup-noise-value-axis range-sim-dup-noise range-tune-dup-plant
    """.split()
)
"""Cases run only with --extended: more of the same kinds (cheap, mostly plain refusals)."""


def E(*names: str) -> tuple[str, ...]:
    return tuple(names)


def build_cases() -> list[Case]:
    cases: list[Case] = []

    def cli(id, cls, desc, argv, expect="refuse", **kw):
        cases.append(
            Case(id=id, cls=cls, desc=desc, argv=list(argv), expect=tuple(expect.split("|")), **kw)
        )

    def api(id, desc, code, expect="refuse", fields=(), **kw):
        cases.append(
            Case(
                id=id,
                cls="python-api",
                desc=desc,
                py=code,
                expect=tuple(expect.split("|")),
                fields=fields,
                **kw,
            )
        )

    # ------------------------------------------------------------------ 1. store -------
    def chunk_op(op: Callable[[Path, Ctx], None], fixture="sweepA"):
        def setup(ctx: Ctx):
            ctx.fixture(fixture, "o")
            ctx.p("o/sweep.nc").unlink()
            op(ctx.p("o"), ctx)

        return setup

    def swap(name_from: str, name_to: str, fixture_from="sweepB"):
        def op(out: Path, ctx: Ctx):
            other = ctx.h.fixtures.get(fixture_from)
            shutil.copyfile(other / "chunks" / name_from, out / "chunks" / name_to)

        return op

    RESUME_A = [*SWEEP_A, "--out", "o", "--resume"]
    ok_data = same_as_fixture("o", "sweepA")
    cli(
        "store-swap-chunk-resume",
        "store",
        "qsmc chunk of another sweep (other θ_b0 values) swapped in, then --resume",
        RESUME_A,
        "refuse|accept",
        setup=chunk_op(swap("qsmc-000000.npz", "qsmc-000000.npz")),
        check=ok_data,
    )
    cli(
        "store-swap-hsmc-chunk-resume",
        "store",
        "hsmc chunk of another sweep swapped in, then --resume",
        RESUME_A,
        "refuse|accept",
        setup=chunk_op(swap("hsmc-000000.npz", "hsmc-000000.npz")),
        check=ok_data,
    )
    cli("store-cross-controller-chunk", "store",
        "hsmc chunk copied over the qsmc chunk of the same run, then --resume",
        RESUME_A, "refuse|accept",
        setup=chunk_op(lambda out, ctx: shutil.copyfile(out / "chunks/hsmc-000000.npz", out / "chunks/qsmc-000000.npz")),
        check=ok_data)  # fmt: skip

    def truncate(frac: float):
        def op(out: Path, ctx: Ctx):
            p = out / "chunks/qsmc-000000.npz"
            data = p.read_bytes()
            p.write_bytes(data[: int(len(data) * frac)])

        return op

    def flip(pos: float):
        def op(out: Path, ctx: Ctx):
            p = out / "chunks/qsmc-000000.npz"
            data = bytearray(p.read_bytes())
            i = int(len(data) * pos)
            data[i] ^= 0xFF
            p.write_bytes(bytes(data))

        return op

    cli(
        "store-truncated-chunk-resume",
        "store",
        "chunk truncated to half its bytes, then --resume",
        RESUME_A,
        "refuse|accept",
        setup=chunk_op(truncate(0.5)),
        check=ok_data,
    )
    cli("store-truncated-chunk-tail", "store", "chunk missing its last 10 bytes, then --resume",
        RESUME_A, "refuse|accept",
        setup=chunk_op(lambda out, ctx: (out / "chunks/qsmc-000000.npz").write_bytes((out / "chunks/qsmc-000000.npz").read_bytes()[:-10])),
        check=ok_data)  # fmt: skip
    cli(
        "store-zero-length-chunk-resume",
        "store",
        "zero-length chunk file, then --resume",
        RESUME_A,
        "refuse|accept",
        setup=chunk_op(truncate(0.0)),
        check=ok_data,
    )
    cli(
        "store-bitflip-chunk-data",
        "store",
        "one byte flipped in a chunk's array data, then --resume",
        RESUME_A,
        "refuse|accept",
        setup=chunk_op(flip(0.5)),
        check=ok_data,
    )
    cli(
        "store-bitflip-chunk-header",
        "store",
        "one byte flipped in a chunk's zip header, then --resume",
        RESUME_A,
        "refuse|accept",
        setup=chunk_op(lambda out, ctx: flip(0.0)(out, ctx) or None),
        check=ok_data,
    )
    cli(
        "store-bitflip-chunk-directory",
        "store",
        "one byte flipped in a chunk's zip central directory, then --resume",
        RESUME_A,
        "refuse|accept",
        setup=chunk_op(flip(0.97)),
        check=ok_data,
    )
    cli(
        "store-garbage-chunk-resume",
        "store",
        "chunk file replaced by text, then --resume",
        RESUME_A,
        "refuse|accept",
        setup=chunk_op(lambda out, ctx: (out / "chunks/qsmc-000000.npz").write_text("hello\n")),
        check=ok_data,
    )

    def string_chunk(out: Path, ctx: Ctx):
        code = (
            "import sys, numpy as np, jaxchair as jc\n"
            "np.savez(sys.argv[1], compute_seconds=np.asarray(0.1), "
            "**{m: np.array(['x', 'y', 'z']) for m in jc.sim.METRIC_NAMES})\n"
            "print('{}')"
        )
        ctx.py_json(code, str(out / "chunks/qsmc-000000.npz"))

    cli(
        "store-chunk-wrong-dtype",
        "store",
        "a chunk with the right names and shapes but string values, then --resume",
        RESUME_A,
        "refuse|accept",
        setup=chunk_op(string_chunk),
        check=ok_data,
    )

    def chunk_dir(out: Path, ctx: Ctx):
        p = out / "chunks/qsmc-000000.npz"
        p.unlink()
        p.mkdir()

    cli(
        "store-chunk-is-directory",
        "store",
        "a chunk path is a directory, then --resume",
        RESUME_A,
        "refuse|accept|fail",
        setup=chunk_op(chunk_dir),
        check=ok_data,
    )

    def chunks_file(out: Path, ctx: Ctx):
        shutil.rmtree(out / "chunks")
        (out / "chunks").write_text("not a folder\n")

    cli(
        "store-chunks-is-file-resume",
        "store",
        "chunks/ is a file, then --resume",
        RESUME_A,
        "refuse|fail",
        setup=chunk_op(chunks_file),
    )

    def runjson(text: str | bytes, keep_chunks=True):
        def op(out: Path, ctx: Ctx):
            if isinstance(text, bytes):
                (out / "run.json").write_bytes(text)
            else:
                (out / "run.json").write_text(text)

        return op

    def runjson_with(drop_chunk: bool = False, **changes):
        def op(out: Path, ctx: Ctx):
            doc = json.loads((out / "run.json").read_text())
            doc.update(changes)
            (out / "run.json").write_text(json.dumps(doc))
            if drop_chunk:  # so that the resumed run must compute with that chunk size
                (out / "chunks/qsmc-000000.npz").unlink()

        return op

    cli(
        "store-runjson-list",
        "store",
        "run.json is a JSON list, then --resume",
        RESUME_A,
        setup=chunk_op(runjson("[1, 2, 3]\n")),
    )
    cli(
        "store-runjson-string",
        "store",
        "run.json is a JSON string, then --resume",
        RESUME_A,
        setup=chunk_op(runjson('"hello"\n')),
    )
    for label, value in (("0", 0), ("null", None), ("string-7", "7"), ("true", True), ("negative", -4),
                         ("float", 2.5), ("huge", 10**12), ("list", [4])):  # fmt: skip
        cli(f"store-runjson-chunk-size-{label}", "store",
            f"run.json with the right spec but chunk_size {json.dumps(value)}, qsmc chunk deleted, then --resume",
            RESUME_A, "refuse", setup=chunk_op(runjson_with(drop_chunk=True, chunk_size=value)),
            msg_re="chunk_size|run.json", check=ok_data,
            msg_strict="an accidental ValueError from inside run_sweep reported as a usage error")  # fmt: skip
    cli(
        "store-runjson-no-chunk-size",
        "store",
        "run.json with the right spec and no chunk_size, then --resume",
        RESUME_A,
        "refuse",
        setup=chunk_op(
            lambda out, ctx: (out / "run.json").write_text(
                json.dumps({"spec": json.loads((out / "run.json").read_text())["spec"]})
            )
        ),
        msg_re="chunk_size|run.json",
    )
    cli(
        "store-runjson-spec-string",
        "store",
        "run.json spec is a string, then --resume",
        RESUME_A,
        setup=chunk_op(runjson_with(spec="not a dict")),
    )
    cli(
        "store-runjson-spec-list",
        "store",
        "run.json spec is a list, then --resume",
        RESUME_A,
        setup=chunk_op(runjson_with(spec=[1, 2])),
    )
    cli(
        "store-runjson-spec-null",
        "store",
        "run.json spec is null, then --resume",
        RESUME_A,
        setup=chunk_op(runjson_with(spec=None)),
    )
    cli(
        "store-runjson-empty",
        "store",
        "zero-length run.json, then --resume",
        RESUME_A,
        setup=chunk_op(runjson("")),
    )
    cli(
        "store-runjson-binary",
        "store",
        "run.json holds non-UTF-8 bytes, then --resume",
        RESUME_A,
        setup=chunk_op(runjson(b"\xff\xfe\x00garbage\x80")),
    )
    cli(
        "store-runjson-deep",
        "store",
        f"run.json nested {DEEP} lists deep, then --resume",
        RESUME_A,
        setup=chunk_op(runjson("[" * DEEP + "]" * DEEP)),
    )
    cli(
        "store-runjson-nan",
        "store",
        "run.json with NaN literals in the spec, then --resume",
        RESUME_A,
        setup=chunk_op(
            lambda out, ctx: (out / "run.json").write_text(
                (out / "run.json").read_text().replace('"T": 0.02', '"T": NaN')
            )
        ),
    )
    cli(
        "store-runjson-directory",
        "store",
        "run.json is a directory, then --resume",
        RESUME_A,
        setup=chunk_op(lambda out, ctx: ((out / "run.json").unlink(), (out / "run.json").mkdir())),
    )
    cli(
        "store-resume-clean",
        "store",
        "control: --resume of a finished run whose sweep.nc was removed",
        RESUME_A,
        "accept",
        setup=chunk_op(lambda out, ctx: None),
        check=ok_data,
    )
    cli(
        "store-resume-missing-chunk",
        "store",
        "control: --resume after one chunk was deleted (recomputed)",
        RESUME_A,
        "accept",
        setup=chunk_op(lambda out, ctx: (out / "chunks/qsmc-000000.npz").unlink()),
        check=ok_data,
    )
    cli(
        "store-resume-nothing",
        "store",
        "--resume into an empty folder",
        [*SWEEP_A, "--out", "o", "--resume"],
        setup=lambda ctx: ctx.p("o").mkdir(),
    )
    cli(
        "store-rerun-without-flags",
        "store",
        "same sweep again into its folder without --resume/--overwrite",
        [*SWEEP_A, "--out", "o"],
        setup=lambda ctx: ctx.fixture("sweepA", "o"),
    )
    cli(
        "store-other-sweep-without-overwrite",
        "store",
        "a different sweep into a sweep folder without --overwrite",
        [*SWEEP_B, "--out", "o"],
        setup=lambda ctx: ctx.fixture("sweepA", "o"),
    )
    cli(
        "store-resume-and-overwrite",
        "store",
        "--resume and --overwrite together",
        [*SWEEP_A, "--out", "o", "--resume", "--overwrite"],
    )
    cli(
        "store-out-is-file",
        "store",
        "sweep --out names an existing file",
        [*SWQ, "--out", "f"],
        files={"f": "user data\n"},
        check=file_survives("f", "user data\n"),
    )

    precious = "my thesis draft\n"
    cli(
        "store-overwrite-user-chunks",
        "store",
        "--overwrite on a folder without run.json but with a user's chunks/ folder holding a user file",
        [*SWQ, "--out", "o", "--overwrite"],
        "refuse|accept",
        files={"o/chunks/thesis.txt": precious},
        check=file_survives("o/chunks/thesis.txt", precious),
    )
    cli(
        "store-overwrite-user-folder-sweep-nc",
        "store",
        "--overwrite on a user's folder (no run.json) holding their own sweep.nc",
        [*SWQ, "--out", "o", "--overwrite"],
        "refuse|accept",
        files={"o/sweep.nc": "my own data\n", "o/notes.txt": "x\n"},
        check=file_survives("o/sweep.nc", "my own data\n"),
    )
    cli(
        "store-fresh-into-folder-with-user-sweep-nc",
        "store",
        "sweep (no --overwrite) into a user's folder (no run.json) that holds their own sweep.nc",
        [*SWQ, "--out", "o"],
        "refuse|accept",
        files={"o/sweep.nc": "my own data\n"},
        check=file_survives("o/sweep.nc", "my own data\n"),
    )
    cli(
        "store-fresh-into-folder-with-user-png",
        "store",
        "sweep (no --overwrite) into a user's folder (no run.json) holding their stability_map.png",
        [*SWQ, "--out", "o"],
        "refuse|accept",
        files={"o/stability_map.png": "my picture\n"},
        check=file_survives("o/stability_map.png", "my picture\n"),
    )
    cli(
        "store-overwrite-chunks-is-user-file",
        "store",
        "--overwrite on a folder (no run.json) where chunks is a user's file",
        [*SWQ, "--out", "o", "--overwrite"],
        "refuse|accept|fail",
        files={"o/chunks": "user file named chunks\n"},
        check=file_survives("o/chunks", "user file named chunks\n"),
    )
    cli(
        "store-resume-dataset-is-directory",
        "store",
        "--resume of a finished run whose sweep.nc is a directory",
        RESUME_A,
        "refuse|fail",
        setup=chunk_op(lambda out, ctx: (out / "sweep.nc").mkdir()),
    )
    cli(
        "store-map-png-is-directory",
        "store",
        "fresh sweep where out/stability_map.png is a directory (fails after computing)",
        [*SWQ, "--out", "o"],
        "refuse|fail",
        setup=lambda ctx: ctx.p("o/stability_map.png").mkdir(parents=True),
    )

    def concurrent(bg_T: str = BG_T):
        def setup(ctx: Ctx):
            ctx.spawn(
                [
                    "sweep",
                    "--controllers",
                    "qsmc",
                    "--theta-b0",
                    "0:0.2:3",
                    "--T",
                    bg_T,
                    "--quiet",
                    "--out",
                    "o",
                ]
            )
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not ctx.p("o/run.json").exists():
                if ctx.background[-1].poll() is not None:
                    raise SetupError("background writer exited early")
                time.sleep(0.2)
            if not ctx.p("o/run.json").exists():
                raise SetupError("background writer never wrote run.json")
            time.sleep(1.0)
            if ctx.background[-1].poll() is not None:
                raise SetupError("background writer finished too early")

        return setup

    def bg_still_running(ctx: Ctx, run: Run):
        if run.rc == 0:
            alive = ctx.background and ctx.background[-1].poll() is None
            return f"second writer accepted while the first was {'still running' if alive else 'running'} in the same folder"
        return None

    cli(
        "store-concurrent-overwrite",
        "store",
        f"a sweep runs in the background (T={BG_T}); a second sweep --overwrite into the same folder",
        [*SWQ, "--out", "o", "--overwrite"],
        "refuse",
        setup=concurrent(),
        check=bg_still_running,
        serial=True,
    )
    cli(
        "store-concurrent-resume",
        "store",
        "a sweep runs in the background; the same sweep --resume into the same folder",
        [
            "sweep",
            "--controllers",
            "qsmc",
            "--theta-b0",
            "0:0.2:3",
            "--T",
            BG_T,
            "--quiet",
            "--out",
            "o",
            "--resume",
        ],
        "refuse",
        setup=concurrent(),
        check=bg_still_running,
        serial=True,
        timeout=40,
        on_timeout="second writer accepted: it computes the same chunks alongside the first in one folder",
    )

    # tune / boundary into foreign folders; hostile job.json
    cli(
        "store-tune-into-sweep-folder",
        "store",
        "tune --out a folder holding a sweep (run.json, chunks)",
        [*TUNE_TINY, "--out", "o"],
        "refuse",
        setup=lambda ctx: ctx.fixture("sweepA", "o"),
        check=lambda ctx, run: (
            "tune wrote job.json into a sweep's folder"
            if run.rc == 0 and ctx.p("o/job.json").exists()
            else None
        ),
    )
    cli(
        "store-boundary-into-sweep-folder",
        "store",
        "boundary --out a folder holding a sweep (run.json, chunks)",
        [*BND, "--tol", "20", "--out", "o"],
        "refuse",
        setup=lambda ctx: ctx.fixture("sweepA", "o"),
        check=lambda ctx, run: (
            "boundary wrote boundary.nc into a sweep's folder" if run.rc == 0 else None
        ),
    )
    cli(
        "store-boundary-over-boundary",
        "store",
        "boundary --out a folder holding another boundary run (no --overwrite flag exists)",
        [*BND, "--tol", "30", "--theta-b0", "0:0.1:2", "--out", "o"],
        "refuse",
        setup=lambda ctx: ctx.fixture("boundary", "o"),
        check=lambda ctx, run: (
            "a previous boundary.nc was replaced without being asked to" if run.rc == 0 else None
        ),
    )
    cli(
        "store-boundary-into-tune-folder",
        "store",
        "boundary --out a tuning run's folder",
        [*BND, "--tol", "20", "--out", "o"],
        "refuse",
        setup=lambda ctx: ctx.fixture("tune", "o"),
        check=lambda ctx, run: "boundary wrote into a tuning run's folder" if run.rc == 0 else None,
    )
    cli(
        "store-sweep-into-tune-folder",
        "store",
        "sweep --out a tuning run's folder (no --overwrite)",
        [*SWQ, "--out", "o"],
        "refuse",
        setup=lambda ctx: ctx.fixture("tune", "o"),
        check=lambda ctx, run: (
            "sweep wrote run.json into a tuning run's folder" if run.rc == 0 else None
        ),
    )
    cli(
        "store-tune-into-boundary-folder",
        "store",
        "tune --out a boundary run's folder",
        [*TUNE_TINY, "--out", "o"],
        "refuse",
        setup=lambda ctx: ctx.fixture("boundary", "o"),
        check=lambda ctx, run: "tune wrote into a boundary run's folder" if run.rc == 0 else None,
    )
    cli(
        "store-tune-again-no-overwrite",
        "store",
        "tune into a folder holding a tuning run, no --overwrite",
        [*TUNE_TINY, "--out", "o"],
        setup=lambda ctx: ctx.fixture("tune", "o"),
    )
    cli(
        "store-tune-out-is-file",
        "store",
        "tune --out names a file",
        [*TUNE_TINY, "--out", "f"],
        files={"f": "user data\n"},
        check=file_survives("f", "user data\n"),
    )
    cli(
        "store-boundary-out-is-file",
        "store",
        "boundary --out names a file",
        [*BND, "--tol", "20", "--out", "f"],
        files={"f": "user data\n"},
        check=file_survives("f", "user data\n"),
    )
    cli(
        "store-tune-heldout-user-chunks",
        "store",
        "tune --heldout 2x2 into a fresh folder that holds a user's heldout/paper/chunks/mine.txt",
        [*TUNE_TINY[:-3], "--heldout", "2x2", "--quiet", "--out", "o"],
        "refuse|accept",
        files={"o/heldout/paper/chunks/mine.txt": precious},
        check=file_survives("o/heldout/paper/chunks/mine.txt", precious),
    )
    for label, text in (
        ("list", "[1, 2]\n"),
        ("garbage", "{{{{\n"),
        ("empty", ""),
        ("deep", "[" * DEEP + "]" * DEEP),
    ):
        cli(
            f"store-jobjson-{label}-overwrite",
            "store",
            f"tune --overwrite into a folder whose job.json is {label}",
            [*TUNE_TINY, "--out", "o", "--overwrite"],
            "refuse|accept",
            files={"o/job.json": text},
        )
    cli(
        "store-jobjson-directory-overwrite",
        "store",
        "tune --overwrite into a folder whose job.json is a directory",
        [*TUNE_TINY, "--out", "o", "--overwrite"],
        "refuse",
        setup=lambda ctx: ctx.p("o/job.json").mkdir(parents=True),
    )
    cli(
        "store-jobjson-garbage-no-overwrite",
        "store",
        "tune into a folder whose job.json is garbage (no --overwrite)",
        [*TUNE_TINY, "--out", "o"],
        "refuse",
        files={"o/job.json": "{{{{\n"},
    )
    cli(
        "store-tune-report-is-directory",
        "store",
        "tune --overwrite where report.md is a directory (fails at the very end)",
        [*TUNE_TINY, "--out", "o", "--overwrite"],
        "refuse|fail",
        setup=lambda ctx: ctx.p("o/report.md").mkdir(parents=True),
    )
    cli(
        "store-tune-refusal-leaves-job-json",
        "store",
        "tune of a zero gain (refused: log-space) must not leave job.json behind",
        [*TUNE_TINY, "--gains", "g.json", "--out", "o"],
        "refuse",
        files={"g.json": QSMC % '{"rho1": 0.0}'},
        check=lambda ctx, run: (
            (
                "silent-wrong",
                "refused, but left o/job.json behind, so the next run needs --overwrite",
            )
            if run.rc != 0 and ctx.p("o/job.json").exists()
            else None
        ),
    )

    # ------------------------------------------------------------ 2. TOML types -------
    def toml(id, desc, text, expect="refuse", check=None, extra=(), **kw):
        cli(
            id,
            "toml-types",
            desc,
            [*SPEC_RUN, *extra],
            expect,
            files={"s.toml": text},
            check=check,
            **kw,
        )

    is_not_bool = lambda v: not isinstance(v, bool)  # noqa: E731
    toml(
        "toml-motor-reaction-no",
        'motor_reaction = "no"',
        in_realism('motor_reaction = "no"'),
        check=spec_value(
            "realism.motor_reaction", is_not_bool, "a truthy string turns the motor reaction ON"
        ),
    )
    toml(
        "toml-motor-reaction-false-string",
        'motor_reaction = "false"',
        in_realism('motor_reaction = "false"'),
        check=spec_value(
            "realism.motor_reaction", is_not_bool, "a truthy string turns the motor reaction ON"
        ),
    )
    toml(
        "toml-motor-reaction-int",
        "motor_reaction = 1",
        in_realism("motor_reaction = 1"),
        check=spec_value("realism.motor_reaction", is_not_bool, "an integer taken as a bool"),
    )
    toml(
        "toml-motor-reaction-zero",
        "motor_reaction = 0",
        in_realism("motor_reaction = 0"),
        check=spec_value("realism.motor_reaction", is_not_bool, "an integer taken as a bool"),
    )
    toml(
        "toml-motor-reaction-list",
        "motor_reaction = []",
        in_realism("motor_reaction = []"),
        check=spec_value("realism.motor_reaction", is_not_bool, "a list taken as a bool"),
    )
    toml(
        "toml-motor-reaction-true",
        "control: [realism] motor_reaction = true",
        in_realism("motor_reaction = true"),
        "accept",
        check=spec_value(
            "realism.motor_reaction", lambda v: v is not True, "motor_reaction = true was lost"
        ),
    )
    bool_T = BASE_TOML.replace("T = 0.02", "T = true")
    toml(
        "toml-T-true",
        "T = true (runs 1 s)",
        bool_T,
        check=spec_value(
            "config.T", lambda v: isinstance(v, bool), "a bool horizon taken as T = 1 s"
        ),
    )
    toml("toml-T-string", 'T = "0.02"', BASE_TOML.replace("T = 0.02", 'T = "0.02"'))
    toml("toml-T-zero", "T = 0", BASE_TOML.replace("T = 0.02", "T = 0"))
    toml("toml-T-array", "T = [0.02]", BASE_TOML.replace("T = 0.02", "T = [0.02]"))
    toml(
        "toml-dt-true",
        "dt = true with T = 2 (two 1-s steps)",
        BASE_TOML.replace("T = 0.02", "T = 2\ndt = true"),
        check=spec_value(
            "config.dt", lambda v: isinstance(v, bool), "a bool step taken as dt = 1 s"
        ),
    )
    toml(
        "toml-control-every-true",
        "control_every = true",
        in_config("control_every = true"),
        check=spec_value(
            "config.control_every",
            lambda v: isinstance(v, bool),
            "a bool taken as control_every = 1",
        ),
    )
    toml("toml-control-every-float", "control_every = 2.0", in_config("control_every = 2.0"))
    toml("toml-delay-periods-float", "delay_periods = 1.0", in_config("delay_periods = 1.0"))
    toml("toml-delay-periods-true", "delay_periods = true", in_config("delay_periods = true"))
    toml(
        "toml-theta-fall-true",
        "theta_fall = true",
        in_config("theta_fall = true"),
        check=spec_value(
            "config.theta_fall", lambda v: isinstance(v, bool), "a bool threshold taken as 1 rad"
        ),
    )
    toml(
        "toml-theta-p-max-true",
        "theta_p_max = true",
        in_config("theta_p_max = true"),
        check=spec_value(
            "config.theta_p_max", lambda v: isinstance(v, bool), "a bool range taken as 1 rad"
        ),
    )
    toml("toml-precision-int", "precision = 64", "precision = 64\n" + BASE_TOML)
    toml("toml-precision-float16", 'precision = "float16"', 'precision = "float16"\n' + BASE_TOML)
    toml(
        "toml-controllers-string",
        'controllers = "qsmc" (a string, not a list)',
        BASE_TOML.replace('controllers = ["qsmc"]', 'controllers = "qsmc"'),
        msg_re="controllers",
        check=spec_value("controllers", lambda v: v != ["qsmc"], "a string split into characters"),
    )
    toml(
        "toml-controllers-empty",
        "controllers = []",
        BASE_TOML.replace('controllers = ["qsmc"]', "controllers = []"),
    )
    toml(
        "toml-controllers-int",
        "controllers = [1]",
        BASE_TOML.replace('controllers = ["qsmc"]', "controllers = [1]"),
    )
    toml(
        "toml-controllers-dup",
        'controllers = ["qsmc", "qsmc"]',
        BASE_TOML.replace('controllers = ["qsmc"]', 'controllers = ["qsmc", "qsmc"]'),
    )
    toml(
        "toml-controllers-table",
        "controllers = {a = 1}",
        BASE_TOML.replace('controllers = ["qsmc"]', "controllers = {a = 1}"),
    )
    toml(
        "toml-top-level-seed-random",
        "top-level seed = 7 with a [random] table (replaced by 0)",
        "seed = 7\n" + RANDOM_TOML,
        "refuse|accept",
        check=spec_value(
            "seed", lambda v: v != 7, "the top-level seed = 7 was replaced by the [random] default"
        ),
    )
    toml(
        "toml-top-level-samples-random",
        "top-level samples = 4 with a [random] table lacking samples",
        RANDOM_TOML.replace("samples = 3\n", "").replace(
            'controllers = ["qsmc"]\n', 'controllers = ["qsmc"]\nsamples = 4\n'
        ),
        "refuse|accept",
        check=spec_value("samples", lambda v: v != 4, "the top-level samples = 4 was replaced"),
        msg_re="samples",
    )
    toml(
        "toml-random-misspelt-key",
        "random axis table with a misspelt key (hihg)",
        RANDOM_TOML.replace("high = 0.2}", "high = 0.2, hihg = 5.0}"),
        check=lambda ctx, run: (
            "exit 0; key 'hihg' of random.theta_b0 silently ignored" if run.rc == 0 else None
        ),
    )
    toml(
        "toml-random-uniform-with-std",
        "uniform random axis with a std key (ignored)",
        RANDOM_TOML.replace("high = 0.2}", "high = 0.2, std = 5.0}"),
        check=lambda ctx, run: (
            "exit 0; key 'std' of a uniform axis silently ignored" if run.rc == 0 else None
        ),
    )
    toml(
        "toml-random-normal-with-low-high",
        "normal random axis with low/high keys (ignored)",
        RANDOM_TOML.replace(
            '{distribution = "uniform", low = 0.0, high = 0.2}',
            '{distribution = "normal", mean = 0.1, std = 0.05, low = 0.0, high = 0.2}',
        ),
        check=lambda ctx, run: (
            "exit 0; keys 'low'/'high' of a normal axis silently ignored" if run.rc == 0 else None
        ),
    )
    toml(
        "toml-random-distribution-typo",
        'random axis distribution = "unifrom"',
        RANDOM_TOML.replace('"uniform"', '"unifrom"'),
    )
    toml(
        "toml-random-distribution-int",
        "random axis distribution = 5",
        RANDOM_TOML.replace('"uniform"', "5"),
    )
    toml(
        "toml-random-no-distribution",
        "random axis table without distribution",
        RANDOM_TOML.replace('distribution = "uniform", ', ""),
    )
    toml(
        "toml-random-normal-no-std",
        "normal axis without std",
        RANDOM_TOML.replace(
            '{distribution = "uniform", low = 0.0, high = 0.2}',
            '{distribution = "normal", mean = 0.1}',
        ),
    )
    toml(
        "toml-random-sample-typo",
        "[random] sample = 3 (typo of samples)",
        RANDOM_TOML.replace("samples = 3", "sample = 3"),
    )
    toml(
        "toml-random-samples-true",
        "[random] samples = true",
        RANDOM_TOML.replace("samples = 3", "samples = true"),
    )
    toml(
        "toml-random-samples-float",
        "[random] samples = 3.0",
        RANDOM_TOML.replace("samples = 3", "samples = 3.0"),
    )
    toml(
        "toml-random-seed-true",
        "[random] seed = true",
        RANDOM_TOML.replace("samples = 3", "samples = 3\nseed = true"),
    )
    toml(
        "toml-random-seed-float",
        "[random] seed = 1.5",
        RANDOM_TOML.replace("samples = 3", "samples = 3\nseed = 1.5"),
    )
    toml(
        "toml-random-seed-max-int64",
        "[random] seed = 2**63-1",
        RANDOM_TOML.replace("samples = 3", "samples = 3\nseed = 9223372036854775807"),
        "refuse|accept",
    )
    toml(
        "toml-random-low-string",
        '[random] low = "0"',
        RANDOM_TOML.replace("low = 0.0", 'low = "0"'),
    )
    toml(
        "toml-random-huge-samples",
        "[random] samples = 10**12",
        RANDOM_TOML.replace("samples = 3", "samples = 1000000000000"),
    )
    toml(
        "toml-grid-four-items",
        "grid value with 4 items",
        BASE_TOML.replace("[0.0, 0.2, 3]", "[0.0, 0.2, 3, 4]"),
    )
    toml(
        "toml-grid-count-float",
        "grid count 3.0",
        BASE_TOML.replace("[0.0, 0.2, 3]", "[0.0, 0.2, 3.0]"),
    )
    toml(
        "toml-grid-count-true",
        "grid count true",
        BASE_TOML.replace("[0.0, 0.2, 3]", "[0.0, 0.2, true]"),
    )
    toml(
        "toml-grid-start-string",
        'grid start "0"',
        BASE_TOML.replace("[0.0, 0.2, 3]", '["0", 0.2, 3]'),
    )
    toml(
        "toml-grid-start-nan", "grid start nan", BASE_TOML.replace("[0.0, 0.2, 3]", "[nan, 0.2, 3]")
    )
    toml("toml-grid-stop-inf", "grid stop inf", BASE_TOML.replace("[0.0, 0.2, 3]", "[0.0, inf, 3]"))
    toml(
        "toml-grid-start-bool",
        "grid start true",
        BASE_TOML.replace("[0.0, 0.2, 3]", "[true, 0.2, 3]"),
    )
    toml(
        "toml-grid-table",
        "grid value as a table",
        BASE_TOML.replace("[0.0, 0.2, 3]", "{start = 0.0, stop = 0.2, count = 3}"),
    )
    toml(
        "toml-grid-is-array",
        "grid = [1, 2] (not a table)",
        'controllers = ["qsmc"]\ngrid = [1, 2]\n[config]\nT = 0.02\n',
    )
    toml(
        "toml-grid-huge-count",
        "grid count 10**12",
        BASE_TOML.replace("[0.0, 0.2, 3]", "[0.0, 0.2, 1000000000000]"),
    )
    toml(
        "toml-grid-and-random",
        "[grid] and [random] both",
        BASE_TOML + RANDOM_TABLE,
    )
    toml(
        "toml-duplicate-axis-key",
        "the same grid key twice (TOML duplicate)",
        BASE_TOML + "theta_b0 = [0.0, 0.1, 3]\n",
    )
    toml("toml-fixed-scalar", "fixed = 3", "fixed = 3\n" + BASE_TOML)
    toml("toml-fixed-list", "fixed = [1, 2]", "fixed = [1, 2]\n" + BASE_TOML)
    toml("toml-fixed-string", 'fixed = "x"', 'fixed = "x"\n' + BASE_TOML)
    toml("toml-params-list", "params = [1, 2]", "params = [1, 2]\n" + BASE_TOML)
    toml("toml-params-scalar", "params = 5", "params = 5\n" + BASE_TOML)
    toml("toml-gains-scalar", "gains = 3", "gains = 3\n" + BASE_TOML)
    toml("toml-gains-qsmc-scalar", "[gains] qsmc = 5", BASE_TOML + "[gains]\nqsmc = 5\n")
    toml("toml-gains-qsmc-list", "[gains] qsmc = [1, 2]", BASE_TOML + "[gains]\nqsmc = [1, 2]\n")
    toml(
        "toml-gains-c1-string", '[gains.qsmc] c1 = "1.0"', BASE_TOML + '[gains.qsmc]\nc1 = "1.0"\n'
    )
    toml(
        "toml-gains-c1-bool",
        "[gains.qsmc] c1 = true",
        BASE_TOML + "[gains.qsmc]\nc1 = true\n",
        check=spec_value(
            "gains.qsmc.c1", lambda v: isinstance(v, bool), "a bool gain taken as 1.0"
        ),
    )
    toml(
        "toml-gains-c1-list",
        "[gains.qsmc] c1 = [1.0, 2.0]",
        BASE_TOML + "[gains.qsmc]\nc1 = [1.0, 2.0]\n",
    )
    toml(
        "toml-gains-c1-nested",
        "[gains.qsmc] c1 = [[1.0]]",
        BASE_TOML + "[gains.qsmc]\nc1 = [[1.0]]\n",
    )
    toml(
        "toml-gains-c1-table",
        "[gains.qsmc] c1 = {a = 1}",
        BASE_TOML + "[gains.qsmc]\nc1 = {a = 1}\n",
    )
    toml("toml-gains-unknown-name", "[gains.qsmc] c9 = 1", BASE_TOML + "[gains.qsmc]\nc9 = 1.0\n")
    toml(
        "toml-gains-unswept-controller",
        "[gains.hsmc] for a qsmc-only sweep",
        BASE_TOML + "[gains.hsmc]\nc1 = 1.0\n",
    )
    toml("toml-gains-c1-nan", "[gains.qsmc] c1 = nan", BASE_TOML + "[gains.qsmc]\nc1 = nan\n")
    toml("toml-params-bool", "[params] m_b = true", BASE_TOML + "[params]\nm_b = true\n")
    toml("toml-params-unknown", "[params] foo = 1", BASE_TOML + "[params]\nfoo = 1.0\n")
    toml("toml-params-negative-mass", "[params] m_w = -1", BASE_TOML + "[params]\nm_w = -1.0\n")
    toml("toml-fixed-bool", "[fixed] omega_d = true", BASE_TOML + "[fixed]\nomega_d = true\n")
    toml("toml-fixed-str", '[fixed] omega_d = "10"', BASE_TOML + '[fixed]\nomega_d = "10"\n')
    toml("toml-fixed-unknown", "[fixed] foo = 1", BASE_TOML + "[fixed]\nfoo = 1.0\n")
    toml(
        "toml-fixed-also-swept",
        "[fixed] theta_b0 while it is a grid axis",
        BASE_TOML + "[fixed]\ntheta_b0 = 0.1\n",
    )
    toml("toml-fixed-nested", "[fixed.omega_d] x = 1", BASE_TOML + "[fixed.omega_d]\nx = 1.0\n")
    toml("toml-unknown-top-key", "unknown top-level key Tt", "Tt = 3\n" + BASE_TOML)
    toml("toml-unknown-table", "unknown table [grids]", BASE_TOML + "[grids]\nx = 1\n")
    toml("toml-chunk-size-true", "chunk_size = true", "chunk_size = true\n" + BASE_TOML)
    toml("toml-chunk-size-float", "chunk_size = 2.5", "chunk_size = 2.5\n" + BASE_TOML)
    toml(
        "toml-memory-budget-true",
        "memory_budget_mb = true",
        "memory_budget_mb = true\n" + BASE_TOML,
    )
    toml("toml-noise-seed-negative", "[realism] noise_seed = -1", in_realism("noise_seed = -1"))
    toml("toml-noise-seed-true", "[realism] noise_seed = true", in_realism("noise_seed = true"))
    toml(
        "toml-deep-array",
        f"a value nested {DEEP} arrays deep",
        "x = " + "[" * DEEP + "]" * DEEP + "\n" + BASE_TOML,
    )
    toml(
        "toml-deep-inline-table",
        f"a value nested {DEEP // 10} inline tables deep",
        "x = " + "{a = " * (DEEP // 10) + "1" + "}" * (DEEP // 10) + "\n" + BASE_TOML,
    )
    toml("toml-not-utf8", "spec file with non-UTF-8 bytes", b"[config]\nT = 0.02\n\xff\xfe\n")
    toml("toml-syntax-error", "spec file with a syntax error", "T = = 3\n")
    toml("toml-empty", "empty spec file", "")
    cli(
        "toml-spec-missing",
        "toml-types",
        "--spec names a missing file",
        ["sweep", "--spec", "nope.toml", "--quiet"],
    )
    cli(
        "toml-spec-directory",
        "toml-types",
        "--spec names a directory",
        ["sweep", "--spec", "d", "--quiet"],
        setup=lambda ctx: ctx.p("d").mkdir(),
    )
    cli(
        "toml-spec-dev-zero",
        "toml-types",
        "--spec /dev/zero (endless)",
        ["sweep", "--spec", "/dev/zero", "--quiet"],
    )
    cli(
        "toml-spec-dev-stdin",
        "toml-types",
        "--spec /dev/stdin with stdin closed",
        ["sweep", "--spec", "/dev/stdin", "--quiet"],
    )
    toml("toml-valid-control", "control: a valid spec file", BASE_TOML, "accept")
    toml(
        "toml-flag-overrides",
        "control: --T overrides the file's T",
        BASE_TOML,
        "accept",
        extra=["--T", "0.01"],
        check=spec_value("config.T", lambda v: v != 0.01, "the flag did not override the file"),
    )

    # The two layouts: the flat one is still read; mixing it with today's tables is not.
    toml(
        "toml-flat-T-beside-config",
        "flat T = 0.02 beside a [config] table (two places for one setting)",
        FLAT_TOML + "[config]\ndt = 0.001\n",
        msg_re=r"\[config\]",
    )
    toml(
        "toml-flat-noise-seed-beside-realism",
        "flat noise_seed = 3 beside a [realism] table",
        "noise_seed = 3\n" + in_realism("tau_w_max = 5.0"),
        msg_re=r"\[realism\]",
    )
    toml(
        "toml-fixed-realism-beside-realism",
        "[fixed] tau_w_max (the flat layout's place) beside a [realism] table",
        in_realism("noise_seed = 1") + "[fixed]\ntau_w_max = 1.0\n",
        msg_re="realism",
    )
    toml(
        "toml-fixed-realism-with-config",
        "[fixed] tau_w_max in a document that has [config] but no [realism]",
        BASE_TOML + "[fixed]\ntau_w_max = 1.0\n",
        "refuse|accept",
        msg_re="realism",
        check=all_checks(
            spec_value(
                "realism.tau_w_max", lambda v: v != 1.0, "[fixed] tau_w_max = 1 was not applied"
            ),
            spec_value("fixed.tau_w_max", lambda v: v is not None, "kept as a scenario input"),
        ),
    )
    toml(
        "toml-flat-motor-reaction-no",
        'flat layout: motor_reaction = "no" at the top level',
        'motor_reaction = "no"\n' + FLAT_TOML,
        check=spec_value(
            "realism.motor_reaction", is_not_bool, "a truthy string turns the motor reaction ON"
        ),
    )
    toml(
        "toml-flat-T-true",
        "flat layout: T = true at the top level",
        FLAT_TOML.replace("T = 0.02", "T = true"),
        check=spec_value(
            "config.T", lambda v: isinstance(v, bool), "a bool horizon taken as T = 1 s"
        ),
    )
    toml(
        "toml-flat-fixed-tau-negative",
        "flat layout: [fixed] tau_w_max = -1",
        FLAT_TOML + "[fixed]\ntau_w_max = -1.0\n",
        msg_re="tau_w_max",
    )

    def flat_read(ctx: Ctx, run: Run):
        spec = spec_of_run(ctx)
        if run.rc != 0 or spec is None:
            return None
        want = {
            "config.T": 0.02,
            "config.control_every": 2,
            "realism.noise_seed": 3,
            "realism.motor_reaction": True,
            "realism.tau_w_max": 5.0,
        }
        for key, value in want.items():
            got: Any = spec
            for part in key.split("."):
                got = got.get(part) if isinstance(got, dict) else None
            if got != value:
                return f"exit 0; the flat document's {key.split('.')[-1]} = {value} read as {got!r}"
        if "tau_w_max" in spec.get("fixed", {}):
            return "exit 0; [fixed] tau_w_max kept as a scenario input, not a realism option"
        return None

    toml(
        "toml-flat-layout-control",
        "control: a flat-layout document (T, control_every, noise_seed, motor_reaction at the "
        "top, tau_w_max in [fixed]) is read into [config] and [realism]",
        "noise_seed = 3\nmotor_reaction = true\ncontrol_every = 2\n"
        + FLAT_TOML
        + "[fixed]\ntau_w_max = 5.0\n",
        "accept",
        check=flat_read,
    )

    # ------------------------------------------------------------ 2b. JSON gains -------
    def gj(id, desc, text, expect="refuse", argv=None, check=None, **kw):
        cli(
            id,
            "json-types",
            desc,
            argv or [*SIM, "--gains", "g.json"],
            expect,
            files={"g.json": text},
            check=check,
            **kw,
        )

    gj("json-gain-string", 'gain "1.0" as a string', QSMC % '{"c1": "1.0"}')
    gj("json-gain-bool", "gain true", QSMC % '{"c1": true}')
    gj("json-gain-null", "gain null", QSMC % '{"c1": null}')
    gj("json-gain-list", "gain [1, 2]", QSMC % '{"c1": [1, 2]}')
    gj("json-gain-nested-list", "gain [[1]]", QSMC % '{"c1": [[1]]}')
    gj("json-gain-object", 'gain {"a": 1}', QSMC % '{"c1": {"a": 1}}')
    gj(
        "json-gain-10e400-int",
        "gain 10**400 written as an integer (OverflowError)",
        QSMC % ('{"c1": 1' + "0" * 400 + "}"),
    )
    gj("json-gain-1e400-float", "gain 1e400 (parses to inf)", QSMC % '{"c1": 1e400}')
    gj("json-gain-nan", "gain NaN literal", QSMC % '{"c1": NaN}')
    gj("json-gain-infinity", "gain Infinity literal", QSMC % '{"c1": Infinity}')
    gj("json-gain-neg-infinity", "gain -Infinity literal", QSMC % '{"rho1": -Infinity}')
    gj("json-gain-negative", "gain c1 = -1", QSMC % '{"c1": -1}')
    gj("json-gain-unknown", "unknown gain name", QSMC % '{"c9": 1}')
    gj("json-deep-list", f"gains file nested {DEEP} lists deep", "[" * DEEP + "]" * DEEP)
    gj(
        "json-deep-object",
        f"gains file nested {DEEP} objects deep",
        '{"a": ' * DEEP + "1" + "}" * DEEP,
    )
    gj(
        "json-deep-gain-value",
        f"a gain value nested {DEEP} lists deep",
        QSMC % ('{"c1": ' + "[" * DEEP + "]" * DEEP + "}"),
    )
    gj(
        "json-unknown-top-key",
        'unknown top-level key "gainz" (a misspelt second gains table)',
        '{"controller": "qsmc", "gains": {}, "gainz": {"c1": 5.0}}',
        check=lambda ctx, run: (
            "exit 0; top-level key 'gainz' silently ignored (paper gains used)"
            if run.rc == 0
            else None
        ),
    )
    gj(
        "json-unknown-top-key-comment",
        'unknown top-level key "comment"',
        '{"controller": "qsmc", "gains": {"c1": 1.5}, "comment": "tuned"}',
        "refuse|accept",
    )
    gj("json-no-controller", "no controller key", '{"gains": {"c1": 1.0}}')
    gj("json-controller-int", "controller 5", '{"controller": 5, "gains": {}}')
    gj("json-controller-case", 'controller "QSMC"', '{"controller": "QSMC", "gains": {}}')
    gj("json-gains-null", "gains null", '{"controller": "qsmc", "gains": null}')
    gj("json-gains-list", "gains [1, 2]", '{"controller": "qsmc", "gains": [1, 2]}')
    gj("json-top-list", "top level is a list", "[1, 2]")
    gj("json-empty", "empty gains file", "")
    gj("json-bom", "gains file with a UTF-8 BOM", "\ufeff" + QSMC % '{"c1": 1.5}', "refuse|accept")
    gj(
        "json-not-utf8",
        "gains file with non-UTF-8 bytes",
        b'{"controller": "qsmc", "gains": {"c1": 1.0}}\xff',
    )
    gj("json-trailing-garbage", "valid JSON followed by garbage", QSMC % "{}" + " trailing")
    gj(
        "json-wrong-controller",
        "hsmc gains file for simulate's qsmc",
        '{"controller": "hsmc", "gains": {}}',
    )
    gj(
        "json-duplicate-gain-key",
        'duplicate gain key {"c1": 1, "c1": 2}',
        QSMC % '{"c1": 1.5, "c1": 2.5}',
        "refuse|accept",
    )
    gj(
        "json-valid-control",
        "control: a valid gains file",
        QSMC % '{"c1": 1.5}',
        "accept",
        check=stdout_json_check(
            lambda d: None if d["gains"]["c1"] == 1.5 else f"gains used {d['gains']}"
        ),
    )
    gj("json-gain-huge-finite", "gain 1e308 (finite)", QSMC % '{"c1": 1e308}', "refuse|accept")
    cli(
        "json-gains-dev-zero",
        "json-types",
        "--gains /dev/zero (endless)",
        [*SIM, "--gains", "/dev/zero"],
    )
    cli(
        "json-gains-dev-stdin",
        "json-types",
        "--gains /dev/stdin with stdin closed",
        [*SIM, "--gains", "/dev/stdin"],
    )
    cli(
        "json-gains-directory",
        "json-types",
        "--gains names a directory",
        [*SIM, "--gains", "d"],
        setup=lambda ctx: ctx.p("d").mkdir(),
    )
    cli(
        "json-gains-missing",
        "json-types",
        "--gains names a missing file",
        [*SIM, "--gains", "nope.json"],
    )
    gj(
        "json-sweep-10e400",
        "sweep --gains with a 10**400 integer gain",
        QSMC % ('{"c1": 1' + "0" * 400 + "}"),
        argv=[*SWQ, "--gains", "g.json", "--out", "o"],
    )
    gj(
        "json-sweep-nan",
        "sweep --gains with a NaN gain",
        QSMC % '{"c1": NaN}',
        argv=[*SWQ, "--gains", "g.json", "--out", "o"],
    )
    gj(
        "json-sweep-deep",
        "sweep --gains nested deep",
        "[" * DEEP + "]" * DEEP,
        argv=[*SWQ, "--gains", "g.json", "--out", "o"],
    )
    gj(
        "json-sweep-unswept-controller",
        "sweep --gains for lqr_pm, not swept",
        '{"controller": "lqr_pm", "gains": {}}',
        argv=[*SWQ, "--gains", "g.json", "--out", "o"],
    )
    cli(
        "json-sweep-two-files-same-controller",
        "json-types",
        "sweep with two --gains files for qsmc (the first is silently dropped)",
        [*SWQ, "--gains", "a.json", "--gains", "b.json", "--out", "o"],
        "refuse",
        files={"a.json": QSMC % '{"c1": 1.5}', "b.json": QSMC % '{"c2": 0.5}'},
        check=spec_value(
            "gains.qsmc.c1", lambda v: v != 1.5, "the first gains file was silently dropped"
        ),
    )
    gj(
        "json-tune-10e400",
        "tune --gains with a 10**400 integer gain",
        QSMC % ('{"c1": 1' + "0" * 400 + "}"),
        argv=[*TUNE_TINY, "--gains", "g.json", "--out", "o"],
    )
    gj(
        "json-tune-deep",
        "tune --gains nested deep",
        '{"a": ' * DEEP + "1" + "}" * DEEP,
        argv=[*TUNE_TINY, "--gains", "g.json", "--out", "o"],
    )
    gj(
        "json-reproduce-10e400",
        "reproduce --gains with a 10**400 integer gain",
        QSMC % ('{"c1": 1' + "0" * 400 + "}"),
        argv=["reproduce", "--T", "0.02", "--case", "1", "--gains", "g.json", "--out", "r"],
    )
    gj(
        "json-boundary-nan",
        "boundary --gains with a NaN gain",
        QSMC % '{"c1": NaN}',
        argv=[*BND, "--tol", "20", "--gains", "g.json", "--out", "o"],
    )

    # ----------------------------------------------------------------- 3. ranges -------
    def rng(id, desc, argv, expect="refuse", **kw):
        cli(id, "ranges", desc, argv, expect, **kw)

    # The world beyond the paper: slope, lean, pushes.
    SWEEP_W = ["sweep", "--controllers", "hsmc", "--T", "0.02", "--quiet", "--out", "o"]
    for value in ("1.5707963267948966", "-1.6", "inf", "nan", "1e308"):
        rng(
            f"range-sim-slope-{value}",
            f"simulate --plant slope={value}",
            [*SIM, "--plant", f"slope={value}"],
        )
        rng(
            f"range-sim-param-lean-{value}",
            f"simulate --param lean={value}",
            [*SIM, "--param", f"lean={value}"],
        )
    rng(
        "range-sim-slope-1.5",
        "simulate --plant slope=1.5 (a steep but valid angle)",
        [*SIM, "--plant", "slope=1.5"],
        "accept",
    )
    for text in (
        "100",
        "100:1",
        "100:1:2:3",
        "100:-1:0.2",
        "100:1:-0.2",
        "100:1:1e-9",
        "nan:1:0.2",
        "inf:1:0.2",
        "100:inf:0.2",
        "1e400:1:0.2",
        "::",
        "100:1:0.2,",
    ):
        rng(f"range-sim-push-{text}", f"simulate --push {text}", [*SIM, "--push", text])
    rng(
        "range-sim-push-two",
        "simulate with two pulses",
        [*SIM, "--push", "100:0:0.01", "--push", "-50:0.005:0.01"],
        "accept",
    )
    rng(
        "range-sweep-slope-axis-wide",
        "sweep --plant slope=-2:2:3",
        [*SWEEP_W, "--plant", "slope=-2:2:3"],
    )
    rng(
        "range-sweep-push-duration-short",
        "sweep --push-force 0:100:2 --push-duration 1e-5",
        [*SWEEP_W, "--push-force", "0:100:2", "--push-duration", "1e-5"],
    )
    rng(
        "range-sweep-push-start-negative",
        "sweep --push-start -1:0:2",
        [*SWEEP_W, "--push-force", "50", "--push-duration", "0.01", "--push-start", "-1:0:2"],
    )
    rng(
        "range-sweep-lean-random-wide",
        "sweep --random lean=uniform:-2:2",
        [*SWEEP_W, "--random", "lean=uniform:-2:2", "--samples", "4"],
    )
    rng(
        "range-tune-push-short",
        "tune --push-force 0:100 --push-duration 0:0.1",
        [
            "tune",
            "--controller",
            "hsmc",
            "--push-force",
            "0:100",
            "--push-duration",
            "0:0.1",
            "--steps",
            "1",
            "--out",
            "o",
        ],
    )
    rng(
        "range-tune-slope-box-wide",
        "tune --plant slope=-2:0.1",
        ["tune", "--controller", "hsmc", "--plant", "slope=-2:0.1", "--steps", "1", "--out", "o"],
    )
    rng("range-sim-T-1e300", "simulate --T 1e300", ["simulate", "--T", "1e300"])
    rng("range-sim-dt-1e-300", "simulate --dt 1e-300", [*SIM, "--dt", "1e-300"])
    rng(
        "range-sim-T-1e12",
        "simulate --T 1e12 (a run of years: refuse or warn at once)",
        ["simulate", "--T", "1e12"],
        warn_within=10,
    )
    rng(
        "range-sim-delay-1e9",
        "simulate --delay-periods 1000000000",
        [*SIM, "--delay-periods", "1000000000"],
    )
    rng(
        "range-sim-delay-huge-int",
        "simulate --delay-periods 10**30",
        [*SIM, "--delay-periods", "1" + "0" * 30],
    )
    rng("range-sim-dt-zero", "simulate --dt 0", [*SIM, "--dt", "0"])
    rng("range-sim-dt-negative", "simulate --dt -0.001", [*SIM, "--dt", "-0.001"])
    rng("range-sim-dt-gt-T", "simulate --dt 0.05 --T 0.02", [*SIM, "--dt", "0.05"])
    rng("range-sim-T-not-multiple", "simulate --T 0.0205", ["simulate", "--T", "0.0205"])
    rng("range-sim-T-zero", "simulate --T 0", ["simulate", "--T", "0"])
    rng("range-sim-T-negative", "simulate --T -1", ["simulate", "--T", "-1"])
    rng("range-sim-T-nan", "simulate --T nan", ["simulate", "--T", "nan"])
    rng("range-sim-T-inf", "simulate --T inf", ["simulate", "--T", "inf"])
    rng(
        "range-sim-control-every-not-dividing",
        "simulate --control-every 3 (20 steps)",
        [*SIM, "--control-every", "3"],
    )
    rng(
        "range-sim-control-every-zero", "simulate --control-every 0", [*SIM, "--control-every", "0"]
    )
    rng(
        "range-sim-control-every-huge",
        "simulate --control-every 10**30",
        [*SIM, "--control-every", "1" + "0" * 30],
    )
    rng("range-sim-theta-fall-zero", "simulate --theta-fall 0", [*SIM, "--theta-fall", "0"])
    rng("range-sim-theta-p-max-negative", "simulate --theta-p-max -1", [*SIM, "--theta-p-max=-1"])
    rng(
        "range-sim-delta-m-b-minus-48",
        "simulate --delta-m-b -48 (m_b = 0)",
        [*SIM, "--delta-m-b", "-48"],
    )
    rng("range-sim-param-m-w-zero", "simulate --param m_w=0", [*SIM, "--param", "m_w=0"])
    rng("range-sim-param-r-negative", "simulate --param r=-0.26", [*SIM, "--param", "r=-0.26"])
    rng("range-sim-param-unknown", "simulate --param foo=1", [*SIM, "--param", "foo=1"])
    rng(
        "range-sim-plant-negative-mass",
        "simulate --plant m_w=-20 (a plant-only wheel mass < 0)",
        [*SIM, "--plant", "m_w=-20"],
        msg_re="m_w",
    )
    rng("range-sim-plant-l-negative", "simulate --plant l=-1", [*SIM, "--plant", "l=-1"],
        msg_re=r"\bl\b")  # fmt: skip
    rng("range-sim-plant-unknown", "simulate --plant foo=1", [*SIM, "--plant", "foo=1"])
    rng(
        "range-sim-plant-delta-renamed",
        "simulate --plant-delta l=0.05 (the old flag: refused, naming --plant)",
        [*SIM, "--plant-delta", "l=0.05"],
        msg_re="--plant ",
    )
    rng("range-sim-tau-w-max-negative", "simulate --tau-w-max -1", [*SIM, "--tau-w-max=-1"])
    rng(
        "range-sim-tau-w-max-range",
        "simulate --tau-w-max 1:2:3 (a grid axis where one value is taken)",
        [*SIM, "--tau-w-max", "1:2:3"],
        msg_re="--tau-w-max",
    )
    rng("range-sim-motor-lag-negative", "simulate --motor-lag -1", [*SIM, "--motor-lag=-1"])
    rng(
        "range-sim-noise-negative",
        "simulate --noise theta_b=-0.1",
        [*SIM, "--noise", "theta_b=-0.1"],
    )
    rng("range-sim-noise-unknown", "simulate --noise foo=0.1", [*SIM, "--noise", "foo=0.1"])
    rng(
        "range-sim-seed-2-70",
        "simulate --noise theta_b=0.01 --noise-seed 2**70",
        [*SIM, "--noise", "theta_b=0.01", "--noise-seed", str(2**70)],
        msg_re="seed",
    )
    rng("range-sim-seed-negative", "simulate --noise-seed -1", [*SIM, "--noise-seed=-1"])
    rng(
        "range-sim-seed-renamed",
        "simulate --seed 5 (the old flag: refused, naming --noise-seed)",
        [*SIM, "--seed", "5"],
        msg_re="--noise-seed",
    )
    rng("range-sim-theta-b0-nan", "simulate --theta-b0 nan", [*SIM, "--theta-b0", "nan"])
    rng("range-sim-omega-d-inf", "simulate --omega-d inf", [*SIM, "--omega-d", "inf"])
    rng("range-sim-case-3", "simulate --case 3", [*SIM, "--case", "3"])
    rng("range-sim-precision-16", "simulate --precision float16", [*SIM, "--precision", "float16"])
    rng("range-sim-controller-unknown", "simulate --controller foo", [*SIM, "--controller", "foo"])
    rng(
        "range-sim-model-mismatch",
        "simulate --model conventional --controller qsmc",
        [*SIM, "--model", "conventional", "--controller", "qsmc"],
    )
    rng("range-sim-valid-control", "control: simulate --T 0.02", SIM, "accept")
    rng("range-sweep-T-1e300", "sweep --T 1e300", [*SWQ, "--T", "1e300", "--out", "o"])
    rng("range-sweep-dt-1e-300", "sweep --dt 1e-300", [*SWQ, "--dt", "1e-300", "--out", "o"])
    rng(
        "range-sweep-T-1e12",
        "sweep --T 1e12 (a run of years)",
        [*SWQ, "--T", "1e12", "--out", "o"],
        warn_within=10,
    )
    rng(
        "range-sweep-delay-1e9",
        "sweep --delay-periods 1000000000",
        [*SWQ, "--delay-periods", "1000000000", "--out", "o"],
    )
    # A chunk size beyond the sweep is the sweep (engine.default_chunk_size clamps it to the
    # scenario count): refusing or running a chunk of the 5 scenarios are both right;
    # allocating 10^8 is not.
    rng("range-sweep-chunk-size-1e8", "sweep --chunk-size 100000000 with 5 scenarios",
        ["sweep", "--controllers", "qsmc", "--theta-b0", "0:0.2:5", "--T", "0.02", "--quiet",
         "--chunk-size", "100000000", "--out", "o"], "refuse|accept",
        check=lambda ctx, run: None if run.rc != 0 or ctx.read_json("o/run.json")["chunk_size"] < 1000
        else "exit 0; run.json says chunks of 10^8 scenarios for a 5-scenario sweep")  # fmt: skip
    rng("range-sweep-four-axes-65536", "four grid axes of 65536 points (n_points overflows int64)",
        ["sweep", "--controllers", "qsmc", "--theta-b0", "0:0.2:65536", "--delta-m-b", "0:1:65536",
         "--omega-d", "0:1:65536", "--axis", "l=0.1:0.3:65536", "--T", "0.02", "--quiet", "--out", "o"],
        msg_re="points|scenarios|n_points",
        msg_strict="n_points wraps to 0; refused only by numpy's ValueError inside run_sweep (exit 2)")  # fmt: skip
    rng("range-sweep-three-axes-10000", "three grid axes of 10^4 points (10^12 scenarios)",
        ["sweep", "--controllers", "qsmc", "--theta-b0", "0:0.2:10000", "--delta-m-b", "0:1:10000",
         "--omega-d", "0:1:10000", "--T", "0.02", "--quiet", "--out", "o"])  # fmt: skip
    rng("range-sweep-samples-1e12", "--random with --samples 10**12",
        ["sweep", "--controllers", "qsmc", "--random", "theta_b0=uniform:0:0.2", "--samples", "1000000000000",
         "--T", "0.02", "--quiet", "--out", "o"])  # fmt: skip
    rng("range-sweep-count-zero", "--theta-b0 0:1:0", [*SWQ, "--theta-b0", "0:1:0"])
    rng("range-sweep-count-negative", "--theta-b0 0:1:-3", [*SWQ, "--theta-b0", "0:1:-3"])
    rng("range-sweep-count-float", "--theta-b0 0:1:3.5", [*SWQ, "--theta-b0", "0:1:3.5"])
    rng("range-sweep-stop-lt-start", "--theta-b0 1:0:3", [*SWQ, "--theta-b0", "1:0:3"])
    rng("range-sweep-count-one", "--theta-b0 0:1:1", [*SWQ, "--theta-b0", "0:1:1"])
    rng("range-sweep-nan-stop", "--theta-b0 0:nan:3", [*SWQ, "--theta-b0", "0:nan:3"])
    rng("range-sweep-four-parts", "--theta-b0 0:1:3:4", [*SWQ, "--theta-b0", "0:1:3:4"])
    rng("range-sweep-memory-zero", "--memory-budget-mb 0", [*SWQ, "--memory-budget-mb", "0"])
    rng("range-sweep-memory-negative", "--memory-budget-mb -1", [*SWQ, "--memory-budget-mb=-1"])
    rng(
        "range-sweep-memory-tiny",
        "control: --memory-budget-mb 1e-300 (one scenario per chunk)",
        [*SWQ, "--memory-budget-mb", "1e-300", "--out", "o"],
        "accept|refuse",
    )
    rng("range-sweep-chunk-size-zero", "--chunk-size 0", [*SWQ, "--chunk-size", "0"])
    rng("range-sweep-host-devices-zero", "--host-devices 0", [*SWQ, "--host-devices", "0"])
    rng(
        "range-sweep-host-devices-huge",
        "--host-devices 100000",
        [*SWQ, "--host-devices", "100000", "--out", "o"],
        "refuse|accept",
    )
    rng("range-sweep-seed-2-70", "--random ... --seed 2**70",
        ["sweep", "--controllers", "qsmc", "--random", "theta_b0=uniform:0:0.2", "--samples", "3",
         "--seed", str(2**70), "--T", "0.02", "--quiet", "--out", "o"])  # fmt: skip
    rng("range-sweep-seed-negative", "--seed -1 with --random",
        ["sweep", "--controllers", "qsmc", "--random", "theta_b0=uniform:0:0.2", "--samples", "3", "--seed=-1",
         "--T", "0.02", "--quiet"])  # fmt: skip
    rng(
        "range-sweep-noise-seed-2-70",
        "--noise theta_b=0.01 --noise-seed 2**70",
        [*SWQ, "--noise", "theta_b=0.01", "--noise-seed", str(2**70), "--out", "o"],
    )
    rng(
        "range-sweep-delta-m-b-negative-mass",
        "--delta-m-b -60:0:3 (m_b < 0)",
        [*SWQ, "--delta-m-b", "-60:0:3"],
    )
    rng(
        "range-sweep-k1-negative",
        "--controllers hsmc --axis k1=-1:1:3",
        [
            "sweep",
            "--controllers",
            "hsmc",
            "--theta-b0",
            "0.1",
            "--axis",
            "k1=-1:1:3",
            "--T",
            "0.02",
            "--quiet",
        ],
    )
    rng(
        "range-sweep-m-b-zero",
        "--axis m_b=0:48:3",
        [*SWQ[:3], "--T", "0.02", "--quiet", "--axis", "m_b=0:48:3"],
    )
    rng("range-sweep-tau-negative", "--tau-w-max -1:1:3", [*SWQ, "--tau-w-max=-1:1:3"])
    rng(
        "range-sweep-noise-negative",
        "--noise theta_b=-0.1:0.1:3",
        [*SWQ, "--noise", "theta_b=-0.1:0.1:3"],
    )
    rng("range-sweep-control-every", "--control-every 3 (20 steps)", [*SWQ, "--control-every", "3"])
    rng("range-sweep-theta-fall-zero", "--theta-fall 0", [*SWQ, "--theta-fall", "0"])
    rng(
        "range-sweep-random-no-samples",
        "--random without --samples",
        [
            "sweep",
            "--controllers",
            "qsmc",
            "--random",
            "theta_b0=uniform:0:0.2",
            "--T",
            "0.02",
            "--quiet",
        ],
    )
    rng(
        "range-sweep-random-bad-dist",
        "--random theta_b0=gauss:0:1",
        [
            "sweep",
            "--controllers",
            "qsmc",
            "--random",
            "theta_b0=gauss:0:1",
            "--samples",
            "3",
            "--quiet",
        ],
    )
    rng(
        "range-sweep-dup-axis",
        "--theta-b0 and --axis theta_b0 both",
        [*SWQ, "--axis", "theta_b0=0:1:3"],
    )
    rng(
        "range-sweep-dup-noise",
        "--noise theta_b and --noise noise_theta_b",
        [*SWQ, "--noise", "theta_b=0:0.1:3", "--noise", "noise_theta_b=0:0.1:3"],
    )
    rng(
        "range-sweep-dup-noise-value-axis",
        "--noise theta_b=0.1 and --noise theta_b=0:0.2:2 (a value and an axis for one state)",
        [*SWQ, "--noise", "theta_b=0.1", "--noise", "theta_b=0:0.2:2", "--out", "o"],
    )
    rng(
        "range-sim-dup-noise",
        "simulate --noise theta_b=0.1 --noise noise_theta_b=0.2 (two stds for one state)",
        [*SIM, "--noise", "theta_b=0.1", "--noise", "noise_theta_b=0.2"],
    )
    rng(
        "range-tune-dup-plant",
        "tune --plant l=0.3:0.35 --plant l=0.3:0.4 (two boxes for one parameter)",
        [*TUNE_TINY, "--plant", "l=0.3:0.35", "--plant", "l=0.3:0.4", "--out", "o"],
    )
    rng(
        "range-sweep-m-b-and-delta",
        "--axis m_b and --delta-m-b swept",
        [*SWQ, "--axis", "m_b=40:50:3", "--delta-m-b", "0:1:3"],
    )
    rng(
        "range-sweep-process-id",
        "--process-id 5 --num-processes 2 --coordinator x:1",
        [*SWQ, "--coordinator", "localhost:1", "--num-processes", "2", "--process-id", "5"],
    )
    rng("range-boundary-tol-zero", "boundary --tol 0", [*BND, "--tol", "0"])
    rng("range-boundary-tol-negative", "boundary --tol -1", [*BND, "--tol=-1"])
    rng("range-boundary-tol-nan", "boundary --tol nan", [*BND, "--tol", "nan"])
    rng(
        "range-boundary-search-unknown",
        "boundary --search foo",
        [*BND[:-5], "--search", "foo", "--tol", "1", "--T", "0.02"],
    )
    rng("range-boundary-search-count-one", "boundary search axis with one point",
        ["boundary", "--controllers", "qsmc", "--theta-b0", "0:0.2:3", "--delta-m-b", "0:0:1", "--search", "delta_m_b",
         "--tol", "1", "--T", "0.02", "--quiet"])  # fmt: skip
    rng("range-boundary-T-1e300", "boundary --T 1e300", [*BND, "--tol", "20", "--T", "1e300"])
    TU = TUNE_TINY
    rng("range-tune-steps-zero", "tune --steps 0", [*TU, "--steps", "0"])
    rng("range-tune-lr-zero", "tune --lr 0", [*TU, "--lr", "0"])
    rng("range-tune-lr-negative", "tune --lr -1", [*TU, "--lr=-1"])
    rng("range-tune-clip-zero", "tune --clip 0", [*TU, "--clip", "0"])
    rng("range-tune-popsize-one", "tune --popsize 1", [*TU, "--popsize", "1"])
    rng("range-tune-patience-negative", "tune --patience -1", [*TU, "--patience=-1"])
    rng("range-tune-risk-cvar-2", "tune --risk cvar:2", [*TU, "--risk", "cvar:2"])
    rng("range-tune-risk-softmax-0", "tune --risk softmax:0", [*TU, "--risk", "softmax:0"])
    rng("range-tune-risk-unknown", "tune --risk foo", [*TU, "--risk", "foo"])
    rng("range-tune-risk-cvar-nan", "tune --risk cvar:nan", [*TU, "--risk", "cvar:nan"])
    rng("range-tune-heldout-1x5", "tune --heldout 1x5", [*TU, "--heldout", "1x5"])
    rng(
        "range-tune-heldout-huge",
        "tune --heldout 100000x100000 (10^10 held-out runs after training)",
        [*TU[:-3], "--heldout", "100000x100000", "--quiet"],
    )
    rng("range-tune-smooth-zero", "tune --smooth-sign-width 0", [*TU, "--smooth-sign-width", "0"])
    rng("range-tune-baseline-batch-zero", "tune --baseline-batch 0", [*TU, "--baseline-batch", "0"])
    rng("range-tune-weight-unknown", "tune --weight foo=1", [*TU, "--weight", "foo=1"])
    rng("range-tune-weight-negative", "tune --weight w_energy=-1", [*TU, "--weight", "w_energy=-1"])
    rng("range-tune-limit-tau-w-zero", "tune --limit-tau-w 0 (a judged limit of 0)",
        [*TU, "--limit-tau-w", "0"])  # fmt: skip
    rng("range-tune-limit-tau-w-negative", "tune --limit-tau-w -1", [*TU, "--limit-tau-w=-1"],
        msg_re=r"> 0|positive")  # fmt: skip
    rng("range-tune-limit-tau-p-nan", "tune --limit-tau-p nan", [*TU, "--limit-tau-p", "nan"])
    rng("range-tune-tau-w-max-negative", "tune --tau-w-max -1 (a clip < 0)",
        [*TU, "--tau-w-max=-1"], msg_re="tau_w_max|tau-w-max")  # fmt: skip
    rng("range-tune-tau-w-max-range", "tune --tau-w-max 1:2 (a box where one value is taken)",
        [*TU, "--tau-w-max", "1:2"], msg_re="--tau-w-max")  # fmt: skip
    rng(
        "range-tune-tau-w-max-zero",
        "tune --tau-w-max 0 (a clip at 0, as simulate --tau-w-max 0 takes it)",
        [*TU, "--tau-w-max", "0", "--out", "o"],
        "refuse|accept",
        check=lambda ctx, run: (
            None
            if run.rc != 0
            or ctx.read_json("o/job.json").get("box", {}).get("realism", {}).get("tau_w_max") == 0
            else "exit 0; tune --tau-w-max 0 did not clip at 0 (job.box.realism)"
        ),
    )
    rng("range-tune-weight-tau-renamed",
        "tune --weight tau_w_max=100 (a limit, not a weight: refused, naming --limit-tau-w)",
        [*TU, "--weight", "tau_w_max=100"], msg_re="--limit-tau-w")  # fmt: skip
    rng("range-tune-theta-lo-gt-hi", "tune --theta-b0 0.6:-0.6", [*TU, "--theta-b0", "0.6:-0.6"])
    rng("range-tune-T-1e12", "tune --T 1e12 (a run of years)", [*TU, "--T", "1e12"], warn_within=10)
    rng("range-tune-train-T-1e300", "tune --train-T 1e300", [*TU, "--train-T", "1e300"])
    rng(
        "range-tune-delay-1e9",
        "tune --delay-periods 1000000000",
        [*TU, "--delay-periods", "1000000000"],
    )
    rng("range-tune-batch-1e9", "tune --batch 1000000000", [*TU, "--batch", "1000000000"])
    rng("range-tune-tune-unknown-gain", "tune --tune c9", [*TU, "--tune", "c9"])
    rng(
        "range-reproduce-T-1e300",
        "reproduce --T 1e300",
        ["reproduce", "--T", "1e300", "--case", "1", "--out", "r"],
    )
    rng(
        "range-reproduce-T-1e12",
        "reproduce --T 1e12 (a run of years)",
        ["reproduce", "--T", "1e12", "--case", "1", "--out", "r"],
        warn_within=10,
    )
    rng("range-reproduce-dt-zero", "reproduce --dt 0", ["reproduce", "--dt", "0", "--out", "r"])

    # ------------------------------------------------------------ 4. one meaning -------
    def om(id, desc, argv, expect="refuse", **kw):
        cli(id, "one-meaning", desc, argv, expect, **kw)

    accepted = lambda what: lambda ctx, run: f"exit 0: {what}" if run.rc == 0 else None  # noqa: E731
    om(
        "one-tune-param-m-w-negative",
        "tune --plant m_w=-1:1 (plant masses <= 0; simulate/sweep refuse m_w <= 0)",
        [*TU, "--plant", "m_w=-1:1", "--out", "o"],
        check=accepted("tune trained on wheel masses in [-1, 1] kg"),
    )
    om(
        "one-tune-param-r-zero",
        "tune --plant r=0 (wheel radius 0)",
        [*TU, "--plant", "r=0", "--out", "o"],
        check=accepted("tune ran with a wheel radius of 0"),
    )
    om(
        "one-tune-param-g-negative",
        "tune --plant g=-9.81",
        [*TU, "--plant", "g=-9.81", "--out", "o"],
        check=accepted("tune ran with negative gravity"),
    )
    om(
        "one-tune-param-J-w-negative",
        "tune --plant J_w=-1:0",
        [*TU, "--plant", "J_w=-1:0", "--out", "o"],
        check=accepted("tune ran with negative inertias"),
    )
    om("one-tune-param-unknown", "tune --plant foo=1:2", [*TU, "--plant", "foo=1:2", "--out", "o"])
    om(
        "one-tune-param-renamed",
        "tune --param m_w=1:2 (the old plant-only flag: refused, naming --plant)",
        [*TU, "--param", "m_w=1:2", "--out", "o"],
        msg_re="--plant",
        check=accepted("tune --param taken"),
    )
    om(
        "one-sim-plant-range",
        "simulate --plant l=0.3:0.4:3 (sweep's grid axis where simulate takes one value)",
        [*SIM, "--plant", "l=0.3:0.4:3"],
        msg_re="--plant",
    )
    om(
        "one-tune-delta-m-b-negative-mass",
        "tune --delta-m-b -60:-50 (m_b < 0; sweep/simulate refuse)",
        [*TU, "--delta-m-b=-60:-50", "--out", "o"],
        check=accepted("tune trained on body masses -12..-2 kg"),
    )
    om(
        "one-sweep-delta-m-b-negative-mass",
        "contrast: sweep --delta-m-b -60:-50:3",
        [*SWQ, "--delta-m-b=-60:-50:3"],
    )
    om(
        "one-sim-delta-m-b-negative-mass",
        "contrast: simulate --delta-m-b -60",
        [*SIM, "--delta-m-b=-60"],
    )
    om(
        "one-tune-m-b-and-delta",
        "tune --plant m_b=40:50 together with the Δm_b range (sweep refuses both)",
        [*TU, "--plant", "m_b=40:50", "--out", "o"],
        check=accepted("tune combined an absolute m_b range with Δm_b"),
    )
    om(
        "one-sweep-m-b-and-delta-fixed",
        "contrast: sweep --axis m_b=40:50:3 --delta-m-b 5",
        [*SWQ[:3], "--T", "0.02", "--quiet", "--axis", "m_b=40:50:3", "--delta-m-b", "5"],
        "refuse|accept",
    )

    def rep_ignored(ctx: Ctx, run: Run):
        if run.rc != 0:
            return None
        text = ""
        for f in ("r/summary.json", "r/report.md"):
            try:
                text += ctx.p(f).read_text(encoding="utf-8")
            except OSError:
                pass
        if "lqr" not in text.lower():
            return "exit 0; the lqr_pm gains file was silently ignored (neither summary nor report mention it)"
        return None

    om(
        "one-reproduce-gains-lqr",
        "reproduce --gains with an LQR gains file (silently ignored)",
        ["reproduce", "--T", "0.02", "--case", "1", "--gains", "g.json", "--out", "r"],
        "refuse",
        files={"g.json": '{"controller": "lqr_pm", "gains": {"q_theta_b": 7.0}}'},
        check=rep_ignored,
    )
    om(
        "one-reproduce-gains-qsmc",
        "control: reproduce --gains with a QSMC gains file",
        ["reproduce", "--T", "0.02", "--case", "1", "--gains", "g.json", "--out", "r"],
        "accept",
        files={"g.json": QSMC % '{"c1": 1.5}'},
    )

    def tune_limits(flag: str, clip: dict[str, float], judged: dict[str, float]):
        """silent-wrong unless job.json clips exactly `clip` (box.realism) and judges
        `judged` (objective; the others at TuneObjective's defaults, 150 and 50 N·m)."""

        def check(ctx: Ctx, run: Run):
            if run.rc != 0:
                return None
            try:
                job = ctx.read_json("o/job.json")
            except (OSError, ValueError):
                return "exit 0 but no job.json"
            realism = job.get("box", {}).get("realism", {})
            got_clip = {k: realism.get(k) for k in ("tau_w_max", "tau_p_max") if k in realism}
            objective = job.get("objective", {})
            want_judged = {"tau_w_max": 150.0, "tau_p_max": 50.0, **judged}
            got_judged = {k: objective.get(k) for k in want_judged}
            if got_clip != clip:
                return f"exit 0; tune {flag} clips {got_clip or 'nothing'} (job.box.realism), not {clip or 'nothing'}"
            if got_judged != want_judged:
                return f"exit 0; tune {flag} judges {got_judged} (job.objective), not {want_judged}"
            return None

        return check

    om(
        "one-tune-tau-w-max",
        "tune --tau-w-max 1 clips the wheel torque (as in sweep/simulate), judged limit unchanged",
        [*TU, "--tau-w-max", "1", "--out", "o"],
        "accept",
        check=tune_limits("--tau-w-max 1", {"tau_w_max": 1.0}, {}),
    )

    def sweep_tau_saturates(ctx: Ctx, run: Run):
        spec = spec_of_run(ctx)
        if run.rc == 0 and spec is not None:
            if spec.get("realism", {}).get("tau_w_max") != 1.0:
                return f"sweep --tau-w-max 1 stored realism = {spec.get('realism')}"
            if "tau_w_max" in spec.get("fixed", {}):
                return f"sweep --tau-w-max 1 stored as a scenario input: fixed = {spec['fixed']}"
        return None

    om(
        "one-sweep-tau-w-max",
        "contrast: sweep --tau-w-max 1 saturates (realism.tau_w_max)",
        [*SWQ, "--tau-w-max", "1", "--out", "o"],
        "accept",
        check=sweep_tau_saturates,
    )
    om(
        "one-tune-tau-p-max",
        "tune --tau-p-max 1 clips the pendulum torque, judged limit unchanged",
        [*TU, "--tau-p-max", "1", "--out", "o"],
        "accept",
        check=tune_limits("--tau-p-max 1", {"tau_p_max": 1.0}, {}),
    )
    om(
        "one-tune-limit-tau-w",
        "tune --limit-tau-w 1 only judges (clips nothing)",
        [*TU, "--limit-tau-w", "1", "--out", "o"],
        "accept",
        check=tune_limits("--limit-tau-w 1", {}, {"tau_w_max": 1.0}),
    )
    om(
        "one-tune-saturate-limits",
        "tune --saturate --limit-tau-w 5 --limit-tau-p 4 clips each motor at its judged limit",
        [*TU, "--saturate", "--limit-tau-w", "5", "--limit-tau-p", "4", "--out", "o"],
        "accept",
        check=tune_limits(
            "--saturate --limit-tau-w 5 --limit-tau-p 4",
            {"tau_w_max": 5.0, "tau_p_max": 4.0},
            {"tau_w_max": 5.0, "tau_p_max": 4.0},
        ),
    )
    om(
        "one-tune-saturate-clip-wins",
        "tune --saturate --limit-tau-w 5 --tau-w-max 3: the clip flag sets the wheel's clip",
        [*TU, "--saturate", "--limit-tau-w", "5", "--tau-w-max", "3", "--out", "o"],
        "accept",
        check=tune_limits(
            "--saturate --limit-tau-w 5 --tau-w-max 3",
            {"tau_w_max": 3.0, "tau_p_max": 50.0},
            {"tau_w_max": 5.0},
        ),
    )
    om(
        "one-sweep-samples-with-grid",
        "sweep --samples 5 with a grid design (silently ignored)",
        [*SWQ, "--samples", "5", "--out", "o"],
        "refuse",
        check=lambda ctx, run: (
            "exit 0; --samples 5 ignored by a 3-point grid sweep" if run.rc == 0 else None
        ),
    )
    om(
        "one-sweep-seed-with-grid",
        "sweep --seed 3 with a grid design (silently ignored)",
        [*SWQ, "--seed", "3", "--out", "o"],
        "refuse|accept",
    )
    om(
        "one-sim-seed-without-noise",
        "simulate --noise-seed 5 without noise (ignored)",
        [*SIM, "--noise-seed", "5"],
        "refuse|accept",
    )
    om(
        "one-sweep-axis-realism-value",
        "sweep --axis tau_w_max=5 (one value of a realism option given by its spec name)",
        [*SWQ, "--axis", "tau_w_max=5", "--out", "o"],
        "refuse|accept",
        check=spec_value(
            "realism.tau_w_max", lambda v: v != 5.0, "--axis tau_w_max=5 was not applied"
        ),
    )
    om(
        "one-sweep-x-equals-y",
        "sweep --x theta_b0 --y theta_b0 (same map axis twice)",
        [*SWQ, "--axis", "omega_d=5:10:2", "--x", "theta_b0", "--y", "theta_b0", "--out", "o"],
        "refuse",
        check=computed_then_exit2("o/sweep.nc", "--x and --y the same axis"),
    )
    om(
        "one-sweep-y-only-axis",
        "1-axis sweep with --y theta_b0 (x defaults to the same axis)",
        [*SWQ, "--y", "theta_b0", "--out", "o"],
        "refuse|accept",
        check=computed_then_exit2("o/sweep.nc", "--y equal to the default x"),
    )
    om(
        "one-sweep-controllers-empty",
        "sweep --controllers ''",
        ["sweep", "--controllers", "", "--theta-b0", "0:0.2:3", "--T", "0.02", "--quiet"],
    )
    om(
        "one-sweep-controllers-trailing-comma",
        "control: sweep --controllers qsmc, (trailing comma)",
        [
            "sweep",
            "--controllers",
            "qsmc,",
            "--theta-b0",
            "0:0.2:3",
            "--T",
            "0.02",
            "--quiet",
            "--out",
            "o",
        ],
        "accept",
    )
    om(
        "one-tune-range-with-count",
        "tune --delta-m-b -30:40:3 (sweep's START:STOP:COUNT form)",
        [*TU, "--delta-m-b=-30:40:3"],
    )
    om(
        "one-sweep-range-without-count",
        "sweep --delta-m-b -30:40 (tune's LOW:HIGH form)",
        [*SWQ, "--delta-m-b=-30:40"],
    )
    om("one-tune-noise-negative", "tune --noise theta_b=-1", [*TU, "--noise", "theta_b=-1"])
    om(
        "one-tune-cmaes-budget-midrun",
        "tune with the default CMA-ES baseline on a tiny budget "
        "(ValueError after the gradient stage)",
        [*TU[:-5], "--heldout", "none", "--quiet", "--out", "o"],
        "refuse|fail",
        check=computed_then_exit2("o/gains.json", "cmaes_search budget ValueError after training"),
    )

    # ------------------------------------------------------------- 5. python API -------
    SC = "model = pendulum(); ctrl = qsmc(); cfg = SimConfig(T=0.02)\n"
    api(
        "api-grid-plain-tuple",
        "SweepSpec(grid=(('theta_b0', 0, 1, 3),)) (a tuple, not GridAxis)",
        "RESULT = SweepSpec(grid=(('theta_b0', 0, 1, 3),), config=SimConfig(T=0.02)).to_dict()",
        fields=E("grid", "GridAxis"),
    )
    api(
        "api-grid-dict",
        "SweepSpec(grid=({'name': 'theta_b0', ...},)) (a dict)",
        "RESULT = SweepSpec(grid=({'name': 'theta_b0', 'start': 0, 'stop': 1, 'count': 3},), config=SimConfig(T=0.02)).to_dict()",
        fields=E("grid", "GridAxis"),
    )
    api(
        "api-grid-not-tuple",
        "SweepSpec(grid=GridAxis(...)) (not wrapped in a tuple)",
        "RESULT = SweepSpec(grid=GridAxis('theta_b0', 0, 1, 3), config=SimConfig(T=0.02)).to_dict()",
        fields=E("grid"),
    )
    api(
        "api-gains-batch",
        "SweepSpec(..., gains={'qsmc': {'c1': [1, 2]}})",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', 0, 1, 3),), controllers=('qsmc',), "
        "gains={'qsmc': {'c1': [1, 2]}}, config=SimConfig(T=0.02)).to_dict()",
        fields=E("c1", "gains"),
    )
    api(
        "api-gains-batch-run",
        "run_sweep of a spec with gains c1 = [1, 2]",
        "s = SweepSpec(grid=(GridAxis('theta_b0', 0, 1, 3),), controllers=('qsmc',), "
        "gains={'qsmc': {'c1': [1, 2]}}, config=SimConfig(T=0.02))\nRESULT = run_sweep(s, progress=False)['balanced'].values.tolist()",
        fields=E("c1", "gains"),
    )
    api(
        "api-gains-not-dict",
        "SweepSpec(..., gains={'qsmc': 5})",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', 0, 1, 3),), controllers=('qsmc',), gains={'qsmc': 5}).to_dict()",
        fields=E("qsmc"),
    )
    api(
        "api-n-points-overflow",
        "SweepSpec with four grid axes of 65536 points: n_points (2**64) must not wrap",
        "s = SweepSpec(grid=tuple(GridAxis(n, 0.0, 1.0, 65536) for n in ('theta_b0', 'omega_d', 'delta_m_b', 'l')))\n"
        "RESULT = s.n_points",
        "refuse|accept",
        fields=E("points", "n_points", "scenarios"),
        check=api_result(
            lambda r: (
                None
                if r == 65536**4
                else f"n_points = {r!r}, not 65536**4 = {65536**4}: int64 overflow"
            )
        ),
    )
    api(
        "api-fixed-not-dict",
        "SweepSpec(..., fixed=3)",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', 0, 1, 3),), fixed=3).to_dict()",
        fields=E("fixed"),
    )
    api(
        "api-params-not-dict",
        "SweepSpec(..., params=[1, 2])",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', 0, 1, 3),), params=[1, 2]).to_dict()",
        fields=E("params"),
    )
    api(
        "api-motor-reaction-string",
        "SweepSpec(..., realism=Realism(motor_reaction='no'))",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', 0, 1, 3),), realism=Realism(motor_reaction='no')).to_dict()",
        fields=E("motor_reaction"),
    )
    api(
        "api-controllers-string",
        "SweepSpec(controllers='qsmc') (a string)",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', 0, 1, 3),), controllers='qsmc').to_dict()",
        fields=E("controller"),
    )
    api(
        "api-simulate-hsmc-gains-for-qsmc",
        "simulate(pendulum(), qsmc(), scenario, HSMCGains())",
        SC
        + "r = simulate(model, ctrl, make_scenario(model), HSMCGains(), config=cfg, record=False)\n"
        "RESULT = metrics_to_python(r.metrics)",
        fields=E("gains", "QSMCGains", "HSMCGains"),
    )
    api(
        "api-simulate-lqr-gains-for-qsmc",
        "simulate(pendulum(), qsmc(), scenario, LQRPendulumGains())",
        SC
        + "r = simulate(model, ctrl, make_scenario(model), LQRPendulumGains(), config=cfg, record=False)\n"
        "RESULT = metrics_to_python(r.metrics)",
        fields=E("gains", "QSMCGains", "LQR"),
    )
    api(
        "api-simulate-gains-dict",
        "simulate(..., gains={'c1': 1.0}) (a dict)",
        SC
        + "r = simulate(model, ctrl, make_scenario(model), {'c1': 1.0}, config=cfg, record=False)\n"
        "RESULT = metrics_to_python(r.metrics)",
        fields=E("gains", "QSMCGains"),
    )
    api(
        "api-simulate-model-mismatch",
        "simulate(conventional(), qsmc(), ...)",
        "m = conventional(); r = simulate(m, qsmc(), make_scenario(m), config=SimConfig(T=0.02), record=False)\n"
        "RESULT = metrics_to_python(r.metrics)",
        fields=E("model", "pendulum", "conventional"),
    )
    api(
        "api-simulate-config-dict",
        "simulate(..., config={'T': 0.02}) (a dict)",
        SC + "r = simulate(model, ctrl, make_scenario(model), config={'T': 0.02}, record=False)\n"
        "RESULT = metrics_to_python(r.metrics)",
        fields=E("config", "SimConfig"),
    )
    api(
        "api-scenario-theta-string",
        "make_scenario(model, theta_b0='0.2')",
        "RESULT = str(make_scenario(pendulum(), theta_b0='0.2').initial.q)",
        fields=E("theta_b0"),
    )
    api(
        "api-scenario-theta-nan",
        "make_scenario(model, theta_b0=nan) (then simulated: NaN metrics)",
        SC
        + "r = simulate(model, ctrl, make_scenario(model, theta_b0=float('nan')), config=cfg, record=False)\n"
        "RESULT = metrics_to_python(r.metrics)",
        fields=E("theta_b0"),
    )
    api(
        "api-scenario-theta-inf",
        "make_scenario(model, theta_b0=inf)",
        "RESULT = str(make_scenario(pendulum(), theta_b0=float('inf')).initial.q)",
        fields=E("theta_b0"),
    )
    api(
        "api-scenario-theta-list",
        "make_scenario(model, theta_b0=[0.1, 0.2])",
        "RESULT = str(make_scenario(pendulum(), theta_b0=[0.1, 0.2]).initial.q)",
        fields=E("theta_b0"),
    )
    api(
        "api-scenario-theta-none",
        "make_scenario(model, theta_b0=None)",
        "RESULT = str(make_scenario(pendulum(), theta_b0=None).initial.q)",
        fields=E("theta_b0"),
    )
    api(
        "api-scenario-omega-inf",
        "make_scenario(model, omega_d=inf)",
        "RESULT = str(make_scenario(pendulum(), omega_d=float('inf')))",
        fields=E("omega_d"),
    )
    api(
        "api-scenario-delta-m-b-negative",
        "make_scenario(model, delta_m_b=-100)",
        "RESULT = str(make_scenario(pendulum(), delta_m_b=-100.0).plant.m_b)",
        fields=E("m_b", "delta_m_b"),
    )
    api(
        "api-scenario-theta-float32",
        "make_scenario(model, theta_b0=np.float32(0.2))",
        "RESULT = str(make_scenario(pendulum(), theta_b0=np.float32(0.2)).initial.q)",
        "accept",
    )
    api(
        "api-simconfig-T-float32",
        "SimConfig(T=np.float32(0.02))",
        "RESULT = SimConfig(T=np.float32(0.02)).n_steps",
        "accept",
    )
    api(
        "api-simconfig-dt-float32",
        "SimConfig(T=0.5, dt=np.float32(0.5))",
        "RESULT = SimConfig(T=0.5, dt=np.float32(0.5)).n_steps",
        "accept",
    )
    api(
        "api-simconfig-control-every-int64",
        "SimConfig(T=0.02, control_every=np.int64(2))",
        "RESULT = SimConfig(T=0.02, control_every=np.int64(2)).control_every",
        "accept",
    )
    api(
        "api-simconfig-delay-int64",
        "SimConfig(T=0.02, delay_periods=np.int64(2))",
        "RESULT = SimConfig(T=0.02, delay_periods=np.int64(2)).delay_periods",
        "accept",
    )
    api(
        "api-simconfig-T-true",
        "SimConfig(T=True)",
        "RESULT = SimConfig(T=True).n_steps",
        fields=E("T"),
    )
    api(
        "api-simconfig-T-string",
        "SimConfig(T='1')",
        "RESULT = SimConfig(T='1').n_steps",
        fields=E("T"),
    )
    api(
        "api-simconfig-control-every-true",
        "SimConfig(T=0.02, control_every=True)",
        "RESULT = SimConfig(T=0.02, control_every=True).control_every",
        fields=E("control_every"),
    )
    api(
        "api-gridaxis-numpy",
        "GridAxis('theta_b0', np.float32(0), np.float32(0.2), np.int64(3))",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', np.float32(0), np.float32(0.2), np.int64(3)),), config=SimConfig(T=0.02)).n_points",
        "accept",
    )
    api(
        "api-gridaxis-count-int64",
        "GridAxis('theta_b0', 0, 0.2, np.int64(3))",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', 0.0, 0.2, np.int64(3)),), config=SimConfig(T=0.02)).n_points",
        "accept",
    )
    api(
        "api-sweepspec-T-float32",
        "SweepSpec(..., config=SimConfig(T=np.float32(0.5)))",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', 0.0, 0.2, 3),), config=SimConfig(T=np.float32(0.5))).config.T",
        "accept",
    )
    api(
        "api-sweepspec-samples-int64",
        "SweepSpec(random=..., samples=np.int64(3))",
        "RESULT = SweepSpec(random=(RandomAxis('theta_b0', 'uniform', 0.0, 0.2),), samples=np.int64(3)).n_points",
        "accept",
    )
    api(
        "api-sweepspec-chunk-int64",
        "SweepSpec(..., chunk_size=np.int64(4))",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', 0.0, 0.2, 3),), chunk_size=np.int64(4)).chunk_size",
        "accept",
    )
    api(
        "api-sweepspec-fixed-float32",
        "SweepSpec(..., fixed={'omega_d': np.float32(10)})",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', 0.0, 0.2, 3),), fixed={'omega_d': np.float32(10)}).fixed",
        "accept",
    )
    api(
        "api-sweepspec-count-bool",
        "GridAxis('theta_b0', 0, 1, True)",
        "RESULT = SweepSpec(grid=(GridAxis('theta_b0', 0.0, 1.0, True),)).n_points",
        fields=E("count"),
    )
    api(
        "api-physical-float32",
        "PhysicalParams(m_b=np.float32(48))",
        "RESULT = float(PhysicalParams(m_b=np.float32(48)).m_b)",
        "accept",
    )
    api(
        "api-qsmc-gains-float32",
        "QSMCGains(c1=np.float32(1))",
        "RESULT = float(QSMCGains(c1=np.float32(1)).c1)",
        "accept",
    )
    api(
        "api-qsmc-gains-bool",
        "QSMCGains(c1=True)",
        "RESULT = str(QSMCGains(c1=True).c1)",
        fields=E("c1"),
    )
    api(
        "api-qsmc-gains-string",
        "QSMCGains(c1='1')",
        "RESULT = str(QSMCGains(c1='1').c1)",
        fields=E("c1"),
    )
    api(
        "api-qsmc-gains-none",
        "QSMCGains(c1=None)",
        "RESULT = str(QSMCGains(c1=None).c1)",
        fields=E("c1"),
    )
    api(
        "api-physical-nan",
        "PhysicalParams(m_b=nan)",
        "RESULT = str(PhysicalParams(m_b=float('nan')))",
        fields=E("m_b"),
    )
    api(
        "api-physical-complex",
        "PhysicalParams(m_b=48+1j)",
        "RESULT = str(PhysicalParams(m_b=48 + 1j))",
        fields=E("m_b"),
    )
    api(
        "api-actuators-negative",
        "Actuators(tau_w_max=-1)",
        "RESULT = str(Actuators(tau_w_max=-1.0))",
        fields=E("tau_w_max"),
    )
    api(
        "api-sensing-negative",
        "Sensing(noise_theta_b=-1)",
        "RESULT = str(Sensing(noise_theta_b=-1.0))",
        fields=E("noise_theta_b"),
    )
    api(
        "api-get-controller-case",
        "get_controller('QSMC')",
        "RESULT = get_controller('QSMC').name",
        fields=E("QSMC", "controller"),
    )
    api(
        "api-from-dict-missing-count",
        "SweepSpec.from_dict with a grid axis lacking count",
        "RESULT = SweepSpec.from_dict({'grid': [{'name': 'theta_b0', 'start': 0, 'stop': 1}]}).to_dict()",
        fields=E("count"),
    )
    api(
        "api-from-dict-grid-list",
        "SweepSpec.from_dict({'grid': [['theta_b0', 0, 1, 3]]})",
        "RESULT = SweepSpec.from_dict({'grid': [['theta_b0', 0, 1, 3]]}).to_dict()",
        fields=E("grid"),
    )
    api(
        "api-from-dict-not-dict",
        "SweepSpec.from_dict('x')",
        "RESULT = SweepSpec.from_dict('x').to_dict()",
        fields=E("spec", "dict"),
    )
    api(
        "api-scenario-box-negative-mass",
        "ScenarioBox(params={'m_w': (-1, 1)})",
        "RESULT = ScenarioBox(params={'m_w': (-1.0, 1.0)}).ranges()",
        fields=E("m_w"),
    )
    api(
        "api-scenario-box-string",
        "ScenarioBox(theta_b0='0.2')",
        "RESULT = ScenarioBox(theta_b0='0.2').ranges()",
        fields=E("theta_b0"),
    )
    api(
        "api-tune-settings-int64",
        "TuneSettings(steps=np.int64(5))",
        "RESULT = TuneSettings(steps=np.int64(5)).steps",
        "accept",
    )
    api(
        "api-tune-settings-bool",
        "TuneSettings(steps=True)",
        "RESULT = TuneSettings(steps=True).steps",
        fields=E("steps"),
    )
    api(
        "api-tunejob-popsize-float",
        "TuneJob(popsize=2.5)",
        "RESULT = TuneJob(popsize=2.5).popsize",
        fields=E("popsize"),
    )
    api(
        "api-tunejob-heldout-short",
        "TuneJob(heldout=(2,))",
        "RESULT = TuneJob(heldout=(2,)).heldout",
        fields=E("heldout"),
    )
    api(
        "api-random-axis-bool",
        "RandomAxis('theta_b0', 'uniform', False, True)",
        "RESULT = SweepSpec(random=(RandomAxis('theta_b0', 'uniform', False, True),), samples=3).to_dict()",
        fields=E("theta_b0", " a", " b"),
    )
    # Realism and the spec's [config]/[realism] pieces (the one options model).
    G3 = "grid=(GridAxis('theta_b0', 0, 1, 3),)"
    for label, table_, fields in (
        ("unknown", "{'tau_w_maxx': 1.0}", ("tau_w_maxx",)),
        ("negative", "{'tau_w_max': -1.0}", ("tau_w_max",)),
        ("nan", "{'noise_theta_b': float('nan')}", ("noise_theta_b",)),
        ("tau-nan", "{'tau_p_max': float('nan')}", ("tau_p_max",)),
        ("lag-inf", "{'motor_lag': float('inf')}", ("motor_lag",)),
        ("bool", "{'tau_w_max': True}", ("tau_w_max",)),
        ("motor-reaction-int", "{'motor_reaction': 1}", ("motor_reaction",)),
        ("seed-bool", "{'noise_seed': True}", ("noise_seed",)),
        ("seed-negative", "{'noise_seed': -1}", ("noise_seed",)),
        ("plant-deltas-unknown", "{'plant_deltas': {'foo': 1.0}}", ("foo", "plant_deltas")),
        ("plant-deltas-nan", "{'plant_deltas': {'l': float('nan')}}", ("plant_deltas", "l")),
        ("not-dict", "[('tau_w_max', 1.0)]", ("realism",)),
    ):
        api(
            f"api-realism-from-dict-{label}",
            f"Realism.from_dict({table_})",
            f"RESULT = Realism.from_dict({table_}).to_dict()",
            fields=fields,
        )
    api(
        "api-realism-array",
        "Realism(tau_w_max=np.array([1.0, 2.0])) (a batch where one value is taken)",
        "RESULT = Realism(tau_w_max=np.array([1.0, 2.0])).to_dict()",
        fields=E("tau_w_max"),
    )
    api(
        "api-realism-roundtrip",
        "control: Realism.from_dict(r.to_dict()) == r",
        "r = Realism(tau_w_max=3.0, motor_lag=0.01, noise_theta_b=0.002, noise_seed=7, "
        "motor_reaction=True, plant_deltas={'b_w': 0.1})\n"
        "RESULT = [Realism.from_dict(r.to_dict()) == r, r.to_dict()]",
        "accept",
        check=api_result(lambda r: None if r and r[0] is True else f"round trip differs: {r!r}"),
    )
    api(
        "api-sweepspec-fixed-realism",
        "SweepSpec(..., fixed={'tau_w_max': 1.0}) (a realism option in fixed)",
        f"RESULT = SweepSpec({G3}, fixed={{'tau_w_max': 1.0}}).to_dict()",
        fields=E("realism"),
    )
    api(
        "api-sweepspec-realism-dict",
        "SweepSpec(..., realism={'tau_w_max': 1.0}) (a dict, not a Realism)",
        f"RESULT = SweepSpec({G3}, realism={{'tau_w_max': 1.0}}).to_dict()",
        fields=E("realism", "Realism"),
    )
    api(
        "api-sweepspec-config-dict",
        "SweepSpec(..., config={'T': 0.02}) (a dict, not a SimConfig)",
        f"RESULT = SweepSpec({G3}, config={{'T': 0.02}}).to_dict()",
        fields=E("config", "SimConfig"),
    )
    api(
        "api-sweepspec-flat-T",
        "SweepSpec(..., T=0.02) (the old flat keyword)",
        f"RESULT = SweepSpec({G3}, T=0.02).to_dict()",
        fields=E("'T'", "config"),
        msg_re="config",  # a note if the refusal does not point to config=SimConfig(T=...)
    )
    api(
        "api-sweepspec-swept-and-realism",
        "SweepSpec(grid tau_w_max, realism=Realism(tau_w_max=2)) (swept and fixed)",
        "RESULT = SweepSpec(grid=(GridAxis('tau_w_max', 0, 1, 3),), "
        "realism=Realism(tau_w_max=2.0)).to_dict()",
        fields=E("tau_w_max"),
    )
    GD = "'grid': [{'name': 'theta_b0', 'start': 0, 'stop': 1, 'count': 3}]"
    api(
        "api-from-dict-flat-and-config",
        "SweepSpec.from_dict with a flat T beside a config table",
        f"RESULT = SweepSpec.from_dict({{{GD}, 'T': 0.02, 'config': {{'dt': 0.001}}}}).to_dict()",
        fields=E("config"),
    )
    api(
        "api-from-dict-fixed-realism-beside-realism",
        "SweepSpec.from_dict with fixed noise_theta_b beside a realism table",
        f"RESULT = SweepSpec.from_dict({{{GD}, 'fixed': {{'noise_theta_b': 0.1}}, "
        "'realism': {'noise_seed': 2}}).to_dict()",
        fields=E("realism"),
    )
    api(
        "api-from-dict-config-unknown",
        "SweepSpec.from_dict with config {'TT': 1}",
        f"RESULT = SweepSpec.from_dict({{{GD}, 'config': {{'TT': 1}}}}).to_dict()",
        fields=E("TT"),
    )
    api(
        "api-from-dict-flat-layout",
        "control: SweepSpec.from_dict of a flat-layout document",
        f"s = SweepSpec.from_dict({{{GD}, 'T': 0.02, 'noise_seed': 3, 'fixed': {{'tau_w_max': 2.0}}}})\n"
        "RESULT = [s.config.T, s.realism.noise_seed, s.realism.tau_w_max, s.fixed]",
        "accept",
        check=api_result(
            lambda r: None if r == [0.02, 3, 2.0, {}] else f"flat layout read as {r!r}"
        ),
    )
    api(
        "api-valid-control",
        "control: simulate(pendulum(), qsmc(), make_scenario(...))",
        SC
        + "RESULT = metrics_to_python(simulate(model, ctrl, make_scenario(model), config=cfg, record=False).metrics)",
        "accept",
    )

    # ---------------------------------------------------------- 6. output errors -------
    def oe(id, desc, argv, expect="refuse|fail", **kw):
        cli(id, "output-errors", desc, argv, expect, **kw)

    oe(
        "out-sim-npz-proc-nope",
        "simulate --out /proc/nope/x.npz",
        [*SIM, "--out", "/proc/nope/x.npz"],
    )
    oe(
        "out-sim-npz-proc",
        "simulate --out /proc/x.npz (parent unwritable)",
        [*SIM, "--out", "/proc/x.npz"],
    )
    oe("out-sim-json-proc", "simulate --json /proc/x.json", [*SIM, "--json", "/proc/x.json"])
    oe(
        "out-sim-json-proc-nope",
        "simulate --json /proc/nope/x.json",
        [*SIM, "--json", "/proc/nope/x.json"],
    )
    oe(
        "out-sim-npz-under-file",
        "simulate --out f/x.npz where f is a file",
        [*SIM, "--out", "f/x.npz"],
        "refuse",
        files={"f": "x\n"},
    )
    oe(
        "out-sim-npz-folder",
        "simulate --out an existing folder",
        [*SIM, "--out", "d"],
        "refuse",
        setup=lambda ctx: ctx.p("d").mkdir(),
    )
    oe(
        "out-sim-json-folder",
        "simulate --json an existing folder",
        [*SIM, "--json", "d"],
        "refuse",
        setup=lambda ctx: ctx.p("d").mkdir(),
    )
    oe(
        "out-sim-npz-under-missing-file-parent",
        "simulate --out f/sub/x.npz where f is a file",
        [*SIM, "--out", "f/sub/x.npz"],
        files={"f": "x\n"},
    )
    oe(
        "out-sim-json-new-folder",
        "control: simulate --json new/sub/m.json (parents created)",
        [*SIM, "--json", "new/sub/m.json"],
        "accept",
        check=lambda ctx, run: (
            None if run.rc != 0 or ctx.p("new/sub/m.json").is_file() else "no metrics file written"
        ),
    )
    oe(
        "out-boundary-proc",
        "boundary --out /proc/x (fails after computing)",
        [*BND, "--tol", "20", "--out", "/proc/x"],
    )
    oe(
        "out-boundary-under-file",
        "boundary --out f/sub where f is a file",
        [*BND, "--tol", "20", "--out", "f/sub"],
        files={"f": "x\n"},
    )
    oe(
        "out-boundary-tol-1e-300",
        "boundary --tol 1e-300 (computes, then fails writing)",
        [*BND, "--tol", "1e-300", "--out", "o"],
        "refuse|fail|accept",
        check=no_stray_tmp("o"),
    )
    oe(
        "out-boundary-nc-is-directory",
        "boundary --out o where o/boundary.nc is a directory",
        [*BND, "--tol", "20", "--out", "o"],
        setup=lambda ctx: ctx.p("o/boundary.nc").mkdir(parents=True),
    )
    oe(
        "out-bench-proc",
        "bench --quick --out /proc/x.json (computes, then cannot write)",
        ["bench", "--quick", "--out", "/proc/x.json"],
        timeout=150,
    )
    oe(
        "out-bench-folder",
        "bench --quick --out an existing folder",
        ["bench", "--quick", "--out", "d"],
        "refuse",
        setup=lambda ctx: ctx.p("d").mkdir(),
    )
    oe("out-sweep-proc", "sweep --out /proc/x", [*SWQ, "--out", "/proc/x"])
    oe(
        "out-sweep-under-file",
        "sweep --out f/sub where f is a file",
        [*SWQ, "--out", "f/sub"],
        files={"f": "x\n"},
    )
    oe("out-tune-proc", "tune --out /proc/x", [*TU, "--out", "/proc/x"])
    oe(
        "out-tune-under-file",
        "tune --out f/sub where f is a file",
        [*TU, "--out", "f/sub"],
        files={"f": "x\n"},
    )
    oe(
        "out-reproduce-proc",
        "reproduce --out /proc/x",
        ["reproduce", "--T", "0.02", "--case", "1", "--out", "/proc/x"],
    )
    oe(
        "out-reproduce-file",
        "reproduce --out names a file",
        ["reproduce", "--T", "0.02", "--case", "1", "--out", "f"],
        "refuse",
        files={"f": "x\n"},
    )
    oe(
        "out-plot-proc",
        "plot a valid sweep with --out /proc/x",
        ["plot", "o", "--out", "/proc/x"],
        setup=lambda ctx: ctx.fixture("sweepA", "o"),
    )
    for name, desc in (
        ("garbage", "a garbage .nc file"),
        ("truncated", "a truncated sweep.nc"),
        ("empty", "a zero-length .nc file"),
        ("foreign", "a valid NetCDF file without the sweep's variables"),
        ("missing_var", "a sweep.nc without its 'balanced' variable"),
        ("bad_spec", "a sweep.nc whose spec attribute is not JSON"),
        ("spec_mismatch", "a sweep.nc whose spec attribute names other axes"),
    ):
        oe(
            f"out-plot-{name.replace('_', '-')}",
            f"plot {desc}",
            ["plot", f"n/{name}.nc", "--out", "p"],
            "refuse|accept" if name == "spec_mismatch" else "refuse",
            setup=lambda ctx: ctx.fixture("ncfiles", "n"),
        )
    oe("out-plot-missing", "plot a missing path", ["plot", "nope"], "refuse")
    oe(
        "out-plot-empty-folder",
        "plot an empty folder",
        ["plot", "d"],
        "refuse",
        setup=lambda ctx: ctx.p("d").mkdir(),
    )
    oe(
        "out-plot-nc-is-directory",
        "plot a folder whose sweep.nc is a directory",
        ["plot", "d"],
        "refuse",
        setup=lambda ctx: ctx.p("d/sweep.nc").mkdir(parents=True),
    )
    oe(
        "out-plot-x-unknown",
        "plot --x foo",
        ["plot", "o", "--x", "foo"],
        "refuse",
        setup=lambda ctx: ctx.fixture("sweepA", "o"),
    )
    oe(
        "out-plot-valid-control",
        "control: plot a valid sweep folder",
        ["plot", "o", "--out", "p"],
        "accept",
        setup=lambda ctx: ctx.fixture("sweepA", "o"),
    )
    oe(
        "out-plot-boundary-nc",
        "plot a boundary.nc (a sweep dataset plus boundary variables)",
        ["plot", "o/boundary.nc", "--out", "p"],
        "accept|refuse",
        setup=lambda ctx: ctx.fixture("boundary", "o"),
    )
    oe(
        "out-plot-tune-folder",
        "plot a tuning run's folder (no sweep.nc)",
        ["plot", "o"],
        "refuse",
        setup=lambda ctx: ctx.fixture("tune", "o"),
    )
    oe(
        "out-plot-y-equals-x",
        "plot --y theta_b0 on a 1-axis dataset (y = the default x)",
        ["plot", "o", "--y", "theta_b0", "--out", "p"],
        "refuse|accept",
        msg_re="--y|axis",
        setup=lambda ctx: ctx.fixture("sweepA", "o"),
    )
    return cases


# =========================================================================================
# Reporting
# =========================================================================================


def markdown(results: list[dict], meta: dict) -> str:
    cols = [o for o in OUTCOMES if any(r["outcome"] == o for r in results)] or ["ok-refused"]
    out = [
        f"# jaxchair hostile-user audit: {meta['python']}",
        "",
        f"{len(results)} cases, {meta['seconds']:.0f} s, {meta['jobs']} jobs, timeout {meta['timeout']:.0f} s, "
        f"RSS limit {meta['mem_limit_mb']:.0f} MiB; {meta['started']}.",
        "",
        "| class | cases | " + " | ".join(cols) + " | defects |",
        "|---|---:|" + "---:|" * len(cols) + "---:|",
    ]
    total = {c: 0 for c in cols}
    for cls in [*CLASSES, *sorted({r["class"] for r in results} - set(CLASSES))]:
        rows = [r for r in results if r["class"] == cls]
        if not rows:
            continue
        counts = {c: sum(r["outcome"] == c for r in rows) for c in cols}
        for c in cols:
            total[c] += counts[c]
        bad = sum(r["outcome"] not in OK and r["outcome"] != "harness-error" for r in rows)
        out.append(
            f"| {cls} | {len(rows)} | "
            + " | ".join(str(counts[c] or "") for c in cols)
            + f" | {bad} |"
        )
    bad_total = sum(r["outcome"] not in OK and r["outcome"] != "harness-error" for r in results)
    out.append(
        f"| **all** | **{len(results)}** | "
        + " | ".join(f"**{total[c]}**" for c in cols)
        + f" | **{bad_total}** |"
    )
    out += [
        "",
        f"## Defective cases ({bad_total})",
        "",
        "| id | outcome | evidence |",
        "|---|---|---|",
    ]
    for r in results:
        if r["outcome"] in OK or r["outcome"] == "harness-error":
            continue
        ev = str(r.get("evidence", ""))[:240]
        if r.get("notes"):
            ev += f" [note: {str(r['notes'][0])[:140]}]"
        ev = ev.replace("|", "\\|").replace("\n", " ")
        out.append(f"| {r['id']} | {r['outcome']} | {ev} |")
    errs = [r for r in results if r["outcome"] == "harness-error"]
    if errs:
        out += ["", "## Harness errors (no verdict)", ""]
        out += [f"- {r['id']}: {r.get('evidence', '')[:200]}" for r in errs]
    notes = [
        r
        for r in results
        if r["outcome"] in OK and (r.get("notes") or r.get("message_ok") is False)
    ]
    if notes:
        out += ["", "## Notes on passing cases", ""]
        out += [
            f"- {r['id']} ({r['outcome']}): {'; '.join(r.get('notes') or [])} — {r.get('evidence', '')[:160]}"
            for r in notes
        ]
    return "\n".join(out) + "\n"


def _sanitize(value: Any) -> Any:
    """Strict-JSON values: non-finite floats become strings."""
    if isinstance(value, dict):
        return {str(k): _sanitize(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_sanitize(v) for v in value]
    if isinstance(value, float) and value != value or value in (float("inf"), float("-inf")):
        return repr(value)
    return value


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--python",
        default=sys.executable,
        help="interpreter of the jaxchair installation under test (default: this one)",
    )
    ap.add_argument(
        "--in-process",
        action="store_true",
        help="run the cases that need no process of their own in this interpreter, serially "
        "(jaxchair must be importable here; the rest still run as subprocesses of --python)",
    )
    ap.add_argument("--out", required=True, type=Path, help="results JSON")
    ap.add_argument(
        "--markdown", type=Path, help="also write the Markdown summary here (default OUT with .md)"
    )
    ap.add_argument("--jobs", type=int, default=2, help="cases run at once (default 2)")
    ap.add_argument("--timeout", type=float, default=90.0, help="seconds per case (default 90)")
    ap.add_argument(
        "--mem-limit-mb", type=float, default=4096.0, help="RSS limit per case (default 4096)"
    )
    ap.add_argument("--only", help="regex: run only the case ids matching it")
    ap.add_argument(
        "--class",
        dest="cls",
        choices=CLASSES,
        action="append",
        help="run only this class (repeatable)",
    )
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    ap.add_argument(
        "--extended", action="store_true", help=f"also the {len(EXTENDED)} extended cases"
    )
    ap.add_argument("--keep", action="store_true", help="keep the temporary folders")
    ap.add_argument("--no-cache", action="store_true", help="no shared JAX compilation cache")
    args = ap.parse_args(argv)

    cases = build_cases()
    ids = [c.id for c in cases]
    dups = {i for i in ids if ids.count(i) > 1}
    if dups:
        print(f"audit: duplicate case ids {sorted(dups)}", file=sys.stderr)
        return 2
    unknown = EXTENDED - set(ids)
    if unknown:
        print(f"audit: EXTENDED names unknown cases {sorted(unknown)}", file=sys.stderr)
        return 2
    if not args.extended:
        cases = [c for c in cases if c.id not in EXTENDED]
    if args.only:
        cases = [c for c in cases if re.search(args.only, c.id)]
    if args.cls:
        cases = [c for c in cases if c.cls in args.cls]
    if args.list:
        for c in cases:
            where = c.process or "-"
            print(f"{c.id:48s} {c.cls:14s} {'|'.join(c.expect):18s} {where:11s} {c.command[:100]}")
        print(f"{len(cases)} cases")
        return 0
    if not os.access(args.python, os.X_OK):
        print(f"audit: --python {args.python!r} is not an executable", file=sys.stderr)
        return 2
    # Every case runs in its own temporary folder: a relative --python (.venv/bin/python)
    # must be made absolute here, but not resolved (a venv's python is a symlink).
    args.python = os.path.abspath(args.python)

    harness = Harness(
        args.python, args.timeout, args.mem_limit_mb, args.keep, not args.no_cache, args.in_process
    )
    if args.in_process:  # this process is now every case's: the audit's settings, then serial
        os.environ.update(harness.env)
        args.jobs = 1
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    t0 = time.monotonic()
    results: dict[str, dict] = {}
    done = 0

    def report(rec: dict) -> None:
        nonlocal done
        done += 1
        results[rec["id"]] = rec
        print(f"[{done:3d}/{len(cases)} {time.monotonic() - t0:6.0f} s] {rec['outcome']:16s} {rec['id']}",
              file=sys.stderr, flush=True)  # fmt: skip

    def interrupted(signum, frame):  # noqa: ARG001
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupted)
    try:
        parallel = [c for c in cases if not c.serial]
        serial = [c for c in cases if c.serial]
        if args.in_process:  # in-process cases share the working directory: one at a time
            parallel, serial = [], sorted(cases, key=lambda c: c.process is None)
        with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            futures = [pool.submit(harness.run_case, c) for c in parallel]
            for fut in concurrent.futures.as_completed(futures):
                try:
                    report(fut.result())
                except Exception as exc:  # noqa: BLE001
                    print(f"audit: internal error {exc!r}", file=sys.stderr)
        for c in serial:
            report(harness.run_case(c))
    except KeyboardInterrupt:
        print("audit: interrupted; writing what finished", file=sys.stderr)
    finally:
        harness.close()
    ordered = [results[c.id] for c in cases if c.id in results]
    meta = {
        "python": args.python,
        "started": started,
        "seconds": time.monotonic() - t0,
        "jobs": args.jobs,
        "timeout": args.timeout,
        "mem_limit_mb": args.mem_limit_mb,
        "n_cases": len(ordered),
        "outcomes": {o: sum(r["outcome"] == o for r in ordered) for o in OUTCOMES},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(_sanitize({"meta": meta, "cases": ordered}), indent=2, allow_nan=False) + "\n",
        encoding="utf-8",
    )
    md = markdown(ordered, meta)
    (args.markdown or args.out.with_suffix(".md")).write_text(md, encoding="utf-8")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
