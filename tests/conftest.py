"""Shared test setup: float64 everywhere (SPEC: "float64 for reproduction")."""

import os
import shutil
import tempfile

import jax
import pytest
from hypothesis import HealthCheck, settings

from jaxchair.runtime import enable_compilation_cache, use_wide_vectors

jax.config.update("jax_enable_x64", True)
# The vector width the CLI compiles for (before JAX's backend starts; bits are the same).
use_wide_vectors()
# Property-based tests: a small budget by default (CI), more with HYPOTHESIS_PROFILE=long.
_common = {"deadline": None, "suppress_health_check": [HealthCheck.function_scoped_fixture]}
settings.register_profile("ci", max_examples=60, **_common)
settings.register_profile("long", max_examples=3000, **_common)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
# Every compile (tests, in-process CLI runs, subprocesses) goes through JAX's persistent
# cache in a folder of this test session only: made by the session's first process
# (xdist's controller, before its workers start; they inherit it), removed by it at the
# end. Tests rebuild the same programs under fresh `jax.jit`s and in both workers; on CPU
# a hit costs about a fifth of the compile. Nothing is kept from one session to the next.
if "JAXCHAIR_TEST_CACHE_OWNER" not in os.environ:
    os.environ["JAXCHAIR_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxchair-test-xla-")
    os.environ["JAXCHAIR_TEST_CACHE_OWNER"] = str(os.getpid())
enable_compilation_cache()


def pytest_unconfigure(config):
    """The process that made the session's cache folder removes it (workers leave it)."""
    if os.environ.get("JAXCHAIR_TEST_CACHE_OWNER") == str(os.getpid()):
        shutil.rmtree(os.environ["JAXCHAIR_CACHE_DIR"], ignore_errors=True)


@pytest.fixture(autouse=True)
def _keep_xla_flags(monkeypatch):
    """CLI commands run in-process set XLA_FLAGS for the backend they would start; keep it
    from leaking into later tests' subprocesses (monkeypatch restores it, or its absence)."""
    original = os.environ.get("XLA_FLAGS")
    monkeypatch.setenv("XLA_FLAGS", original or "")
    if original is None:
        monkeypatch.delenv("XLA_FLAGS")


def pytest_collection_modifyitems(items):
    """`cli` on every test that calls the command line's `main` (in any test module), so
    `-m cli` selects them all without each being decorated by hand."""
    for item in items:
        function = getattr(item, "function", None)
        names = getattr(getattr(function, "__code__", None), "co_names", ())
        if "main" in names:
            item.add_marker(pytest.mark.cli)
