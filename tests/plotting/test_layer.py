"""`jaxchair.plotting` sits below the studies: none of its modules imports a higher layer
(`studies`, `bench`, `cli`), at module level or inside a function."""

from __future__ import annotations

import ast
from pathlib import Path

import jaxchair.plotting

HIGHER = ("jaxchair.studies", "jaxchair.bench", "jaxchair.cli")


def test_plotting_imports_no_higher_layer():
    found = []
    for path in sorted(Path(jaxchair.plotting.__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            found += [f"{path.name}: {n}" for n in names if n.startswith(HIGHER)]
            found += [f"{path.name}: import jaxchair" for n in names if n == "jaxchair"]
    assert found == [], found
