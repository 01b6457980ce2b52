"""The audit harness (`tools/hostile_audit.py`, outside the package) loaded as a module,
once per test process, for the tests that read its catalogue."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

PATH = Path(__file__).resolve().parents[2] / "tools" / "hostile_audit.py"


def load_audit() -> ModuleType:
    """The harness module (registered as `hostile_audit`: its dataclasses resolve their
    annotations there)."""
    module = sys.modules.get("hostile_audit")
    if module is not None:
        return module
    spec = importlib.util.spec_from_file_location("hostile_audit", PATH)
    module = importlib.util.module_from_spec(spec)
    sys.modules["hostile_audit"] = module
    spec.loader.exec_module(module)
    return module
