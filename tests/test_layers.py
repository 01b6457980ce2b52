"""The package's architecture, checked from its source: the layers only import downwards,
no module imports itself back through a circle, and a subpackage's private modules are
reached only from inside it (other layers go through its `__init__`, its public face).

Every `import` counts, the ones inside functions too: an import deferred to call time is
still an arrow between two rooms, and hiding it is how circles crept in before.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxchair"

LAYERS = (
    ("_version", "_validate", "_pytree", "_xla", "runtime"),
    ("physics",),
    ("control",),
    ("sim",),
    ("io",),
    ("plotting",),
    ("studies",),
    ("bench",),
    ("cli", "__main__"),
)
"""Low to high; a module may import from its own layer or a lower one."""

LAYER_OF = {room: rank for rank, rooms in enumerate(LAYERS) for room in rooms}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_package(name: str) -> bool:
    return (PACKAGE.parent / name.replace(".", "/") / "__init__.py").exists()


def exists(name: str) -> bool:
    path = PACKAGE.parent / name.replace(".", "/")
    return path.with_suffix(".py").exists() or (path / "__init__.py").exists()


def imports_of(path: Path) -> list[tuple[str, int]]:
    """The jaxchair modules `path` imports, with line numbers."""
    here = module_name(path)
    package = here if is_package(here) else here.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            # `from a import b` with `b` a module depends on `a.b`, not on `a`'s face.
            modules = [f"{target}.{alias.name}" for alias in node.names]
            found += [(name, node.lineno) for name in modules if exists(name)]
            if not all(exists(name) for name in modules):
                found.append((target, node.lineno))
    return [(name, line) for name, line in found if name.split(".")[0] == "jaxchair"]


def graph() -> dict[str, list[tuple[str, int]]]:
    return {
        module_name(path): imports_of(path)
        for path in sorted(PACKAGE.rglob("*.py"))
        if "__pycache__" not in path.parts
    }


def room(name: str) -> str:
    """The subpackage (or ground-floor module) a module belongs to; '' for the top level."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_room_has_a_layer() -> None:
    rooms = {room(name) for name in graph()} - {""}
    assert rooms <= set(LAYER_OF), f"modules outside the layer table: {rooms - set(LAYER_OF)}"


def test_imports_only_run_downwards() -> None:
    upward = [
        f"{source}:{line} imports {target}"
        for source, targets in graph().items()
        if room(source)
        for target, line in targets
        if target == "jaxchair" or LAYER_OF[room(target)] > LAYER_OF[room(source)]
    ]
    assert not upward, "imports that run back up:\n" + "\n".join(upward)


def test_no_private_imports_across_rooms() -> None:
    private = [
        f"{source}:{line} imports {target}"
        for source, targets in graph().items()
        if room(source)
        for target, line in targets
        if room(target) != room(source)
        and any(part.startswith("_") for part in target.split(".")[2:])
    ]
    assert not private, "private modules reached from another room:\n" + "\n".join(private)


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in edges.get(node, ()):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return found


def test_no_import_circles() -> None:
    edges = {source: {t for t, _ in targets} for source, targets in graph().items()}
    # A package's face imports its own modules; a module importing its own package's face
    # back is the circle this finds.
    found = cycles(edges)
    assert not found, "import circles:\n" + "\n".join(" -> ".join(c) for c in found)


@pytest.mark.parametrize(
    ("edges", "expected"),
    [
        ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
        ({"a": {"b"}, "b": {"a"}}, [["a", "b"]]),
        ({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}, [["a", "b", "c"]]),
    ],
)
def test_the_circle_finder_finds_circles(edges, expected) -> None:
    assert cycles(edges) == expected
