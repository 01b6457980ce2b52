"""How a command reports: bad input in one line (exit 2), a failed run in one line (exit 1),
Ctrl-C (exit 130), and the traceback only with `--debug` or `JAXCHAIR_DEBUG=1`."""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from jaxchair._validate import InputError, env_flag


class UsageError(Exception):
    """Bad command-line input: reported in one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage dump
        raise UsageError(f"{self.prog}: {message}")


DEBUG = False
"""Set by `main` for the command it runs (`--debug`)."""


def debug() -> bool:
    """Whether to show tracebacks: `--debug`, or `JAXCHAIR_DEBUG` true (1, true, yes, on).
    A value that is not a boolean reads as false here: `check_environment` refuses it."""
    return bool(DEBUG or env_flag("JAXCHAIR_DEBUG", strict=False))


ENV_FLAGS = ("JAXCHAIR_DEBUG", "JAXCHAIR_NO_CACHE")
"""The boolean environment variables a command reads (`jaxchair._validate.env_flag`)."""


def check_environment() -> None:
    """Refuse (`ValueError`, exit 2) a boolean environment variable that is not one."""
    for name in ENV_FLAGS:
        env_flag(name)


def robust_output() -> None:
    """Let stdout and stderr print every character: on a stream whose encoding lacks one
    (`PYTHONIOENCODING=ascii`, a C locale) it is written as an escape (`\\u03b8` for θ)
    instead of failing the command; UTF-8 streams are unchanged."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is None:
            continue
        try:
            reconfigure(errors="backslashreplace")
        except (ValueError, OSError):  # a closed or foreign stream: leave it as it is
            pass


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if isinstance(exc, (ValueError, UsageError)):
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def failed(what: str, exc: BaseException, partial: str | None) -> int:
    if debug():
        traceback.print_exception(exc)
    kept = f"; {partial}" if partial else ""
    print(f"jaxchair: {what}: {one_line(exc)}{kept}", file=sys.stderr)
    return 1


def computing(
    compute: Callable[[], Any], finish: Callable[[Any], None], partial: str | None = None
) -> int:
    """Run the compute stage, then `finish` (report, write). Input has been validated, so an
    error here is a failure of the run: exit 1 with one line (`partial`: where the work
    finished so far is kept)."""
    try:
        result = compute()
    except KeyboardInterrupt:
        kept = f"; {partial}" if partial else ""
        print(f"jaxchair: interrupted{kept}", file=sys.stderr)
        return 130
    except (UsageError, InputError):
        raise  # bad input found only now (before anything was written): exit 2 all the same
    except Exception as exc:  # noqa: BLE001 - every failure becomes one line (or --debug)
        return failed("the run failed", exc, partial)
    try:
        finish(result)
    except Exception as exc:  # noqa: BLE001
        return failed("writing the results failed", exc, partial)
    return 0


def run_stage(
    compute: Callable[[], Any], finish: Callable[[Any], None], partial: str | None = None
) -> int:
    """`computing`, looked up here at call time: the one seam where tests replace the
    compute stage (`jaxchair.cli._app.computing`) to check that every input is judged
    before it."""
    return computing(compute, finish, partial)


def check_writable(path: Path, what: str, folder: bool = False) -> None:
    from jaxchair.io import check_writable as check

    check(path, what, folder=folder)


def timed_log() -> Callable[[str], None]:
    """A progress printer to stderr, each line stamped with the seconds since now."""
    start = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - start:6.1f} s] {msg}", file=sys.stderr, flush=True)

    return log
