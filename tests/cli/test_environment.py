"""The process around a command: boolean environment variables read as booleans (a "0"
is off), and output to a stream that cannot encode θ or ω still prints (escaped)."""

from __future__ import annotations

import io
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxchair import cli, runtime
from jaxchair._validate import ENV_FALSE, ENV_TRUE, env_flag
from jaxchair.cli import _app

NAMES = ("JAXCHAIR_DEBUG", "JAXCHAIR_NO_CACHE")
# The documented spellings in any case with spaces around, and anything else.
spelled = st.sampled_from(ENV_TRUE + ENV_FALSE).flatmap(
    lambda word: st.tuples(
        st.lists(st.booleans(), min_size=len(word), max_size=len(word)),
        st.sampled_from(["", " ", "\t"]),
    ).map(
        lambda cased: (
            cased[1]
            + "".join(c.upper() if up else c for c, up in zip(word, cased[0], strict=True))
            + cased[1]
        )
    )
)
values = st.one_of(spelled, st.text(max_size=8).filter(lambda t: "\x00" not in t))


@given(name=st.sampled_from(NAMES), value=values)
def test_boolean_variables_are_read_as_booleans_or_refused(name, value):
    with pytest.MonkeyPatch.context() as mp:  # one example's environment, not the next's
        for other in NAMES:
            mp.delenv(other, raising=False)
        mp.setenv(name, value)
        word = value.strip().lower()
        if word in ENV_TRUE + ENV_FALSE:
            assert env_flag(name) is (word in ENV_TRUE)
            _app.check_environment()
        else:
            with pytest.raises(ValueError, match=f"environment variable {name}="):
                env_flag(name)
            with pytest.raises(ValueError, match=name):
                _app.check_environment()
            assert env_flag(name, strict=False) is False


def test_unset_is_false(monkeypatch):
    for name in NAMES:
        monkeypatch.delenv(name, raising=False)
        assert env_flag(name) is False


def _main(capsys, *argv: str) -> tuple[int, str]:
    code = cli.main(list(argv))
    return code, capsys.readouterr().err


def test_debug_0_is_off_and_a_bad_value_is_refused_in_one_line(capsys, monkeypatch):
    monkeypatch.setenv("JAXCHAIR_DEBUG", "0")
    code, err = _main(capsys, "simulate", "--T", "x")
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    monkeypatch.setenv("JAXCHAIR_DEBUG", "1")
    code, err = _main(capsys, "simulate", "--T", "x")
    assert code == 2 and "Traceback" in err
    monkeypatch.setenv("JAXCHAIR_DEBUG", "maybe")
    code, err = _main(capsys, "simulate", "--T", "0.01")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "JAXCHAIR_DEBUG='maybe': expected a boolean" in err


def test_no_cache_0_keeps_the_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("JAXCHAIR_NO_CACHE", "1")
    assert runtime.enable_compilation_cache() is None
    monkeypatch.setenv("JAXCHAIR_NO_CACHE", "maybe")
    with pytest.raises(ValueError, match="JAXCHAIR_NO_CACHE"):
        runtime.enable_compilation_cache()
    # "0" keeps it on, in the folder the test session already uses (conftest).
    monkeypatch.setenv("JAXCHAIR_NO_CACHE", "0")
    import os

    assert runtime.enable_compilation_cache() == os.environ["JAXCHAIR_CACHE_DIR"]


@pytest.mark.parametrize("encoding", ["ascii", "latin-1"])
def test_help_and_errors_print_on_a_stream_without_greek_letters(monkeypatch, encoding):
    """`PYTHONIOENCODING=ascii jaxchair sweep --help` exited 2 as "bad input"."""
    out = io.TextIOWrapper(io.BytesIO(), encoding=encoding)
    err = io.TextIOWrapper(io.BytesIO(), encoding=encoding)
    monkeypatch.setattr(sys, "stdout", out)
    monkeypatch.setattr(sys, "stderr", err)
    with pytest.raises(SystemExit) as done:
        cli.main(["sweep", "--help"])
    assert done.value.code == 0
    out.flush()
    text = out.buffer.getvalue().decode(encoding)
    assert "initial pitch \\u03b8_b0" in text  # θ, escaped
    # Bad input holding a Greek letter is still bad input, told in one line.
    assert cli.main(["simulate", "--T", "θ"]) == 2
    err.flush()
    line = err.buffer.getvalue().decode(encoding)
    assert "not a number: '\\u03b8'" in line and len(line.strip().splitlines()) == 1
