"""The API reference covers every public name, as optax's docs check theirs.

Every name in `jaxchair.__all__` and in the `__all__` of each public subpackage (every
`jaxchair.<name>` without a leading underscore that declares one) must be documented in
`docs/api/*.md`: by a `::: path` directive of its own, or as a member listed under a
directive (`options: members: [...]`), or under a module directive that lists no members
(mkdocstrings then documents all of them). A name counts as documented wherever the same
object is (`jaxchair.Model` documented covers `jaxchair.physics.Model`). The `__all__`s are
read when the test runs, so a name added anywhere shows up here until its entry is written.
"""

from __future__ import annotations

import functools
import importlib
import pkgutil
import re
import types
from pathlib import Path

import pytest

import jaxchair

API = Path(__file__).resolve().parents[2] / "docs" / "api"
# Values so small that Python may share one object between unrelated names: for these a
# documented object counts only under the same name.
SHARED = (int, float, str, bool, bytes, type(None))


def resolve(path: str):
    """The object a dotted path names: the longest importable module, then attributes."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for name in parts[i:]:
            obj = getattr(obj, name)
        return obj
    raise ImportError(path)


def directives() -> list[tuple[str, list[str] | None | bool]]:
    """`(path, members)` of every `::: path` in docs/api: members the list under
    `options: members:`, False for `members: false`, None where none is given."""
    found = []
    for page in sorted(API.glob("*.md")):
        lines = page.read_text().splitlines()
        for i, line in enumerate(lines):
            m = re.match(r":::\s+(\S+)\s*$", line)
            if not m:
                continue
            members: list[str] | None | bool = None
            for nxt in lines[i + 1 :]:
                if nxt.strip() and not nxt.startswith(" "):
                    break  # the directive's indented options end here
                if re.match(r"\s+members:\s*false\s*$", nxt):
                    members = False
                elif re.match(r"\s+members:\s*$", nxt):
                    members = []
                elif isinstance(members, list) and (item := re.match(r"\s+-\s+(\S+)", nxt)):
                    members.append(item.group(1))
            found.append((m.group(1), members))
    return found


@functools.cache
def documented() -> tuple[set[int], set[tuple[str, int]]]:
    """The ids of the objects the reference documents, and their (name, id) pairs."""
    objects: list[tuple[str, object]] = []
    for path, members in directives():
        obj = resolve(path)
        objects.append((path.rsplit(".", 1)[-1], obj))
        if isinstance(members, list):
            objects += [(name, getattr(obj, name)) for name in members]
        elif members is None and isinstance(obj, types.ModuleType):
            names = getattr(obj, "__all__", [n for n in vars(obj) if not n.startswith("_")])
            objects += [(name, getattr(obj, name)) for name in names]
    return {id(o) for _, o in objects}, {(n, id(o)) for n, o in objects}


def public_faces() -> list[types.ModuleType]:
    """`jaxchair` and each public subpackage or module of it that declares `__all__`."""
    faces = [jaxchair]
    for info in pkgutil.iter_modules(jaxchair.__path__):
        if not info.name.startswith("_"):
            module = importlib.import_module(f"jaxchair.{info.name}")
            if hasattr(module, "__all__"):
                faces.append(module)
    return faces


def public_names() -> list[str]:
    return [f"{face.__name__}.{name}" for face in public_faces() for name in face.__all__]


def test_every_directive_resolves():
    for path, members in directives():
        obj = resolve(path)  # raises on a stale path
        for name in members or []:
            assert hasattr(obj, name), f"docs/api: {path} has no member {name!r}"


def test_the_faces_checked_include_the_layers():
    names = {face.__name__ for face in public_faces()}
    assert {"jaxchair", "jaxchair.physics", "jaxchair.control", "jaxchair.sim"} <= names
    assert {"jaxchair.io", "jaxchair.studies"} <= names


@pytest.mark.parametrize("qualified", public_names())
def test_public_name_is_in_the_api_reference(qualified):
    ids, pairs = documented()
    module, name = qualified.rsplit(".", 1)
    obj = getattr(importlib.import_module(module), name)
    key = (name, id(obj)) if isinstance(obj, SHARED) else None
    covered = key in pairs if key else id(obj) in ids
    assert covered, (
        f"{qualified} is public (in {module}.__all__) but docs/api/*.md documents it nowhere: "
        "add a `::: ` directive or a `members:` entry for it"
    )
