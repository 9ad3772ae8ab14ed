"""The package's layout: imports run only downward, from the CLI to the stages to io/render.

Every import in every module is read from its source (function-level imports included, since
those are what hid the old circles), so a new upward import fails here, by name.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "autofdp"

#: Lowest first. A module may import its own layer's modules and those of lower layers only.
LAYERS = [
    ("autofdp.errors", "autofdp.resources", "autofdp.fapu"),  # and the root: __version__
    ("autofdp.io", "autofdp.geometry"),
    ("autofdp.render", "autofdp.detect"),
    ("autofdp.label",),
    ("autofdp.rig",),
    ("autofdp.animate",),
    ("autofdp.capture",),  # detect + animate's FapStream: a video of a face -> FAPs
    ("autofdp.review",),
    ("autofdp.workflow",),
    ("autofdp.cli", "autofdp.__main__"),
]


def _modules() -> dict[str, Path]:
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found[name] = path
    return found


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules ``name`` imports (``from autofdp.x import y`` counts y if a module)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            targets = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        for target in targets:
            if target in known and target != name:
                out.add(target)
    return out


def _layer(name: str) -> int:
    if name == "autofdp":
        return 0
    best = None
    for index, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if name == prefix or name.startswith(prefix + "."):
                if best is None or len(prefix) > best[1]:
                    best = (index, len(prefix))
    assert best is not None, f"{name} is in no layer of tests/test_layout.py"
    return best[0]


GRAPH = {name: _imports(name, path, set(_modules())) for name, path in _modules().items()}


def test_every_module_is_in_a_layer_and_imports_only_downward():
    upward = [f"{name} (layer {_layer(name)}) imports {target} (layer {_layer(target)})"
              for name, targets in GRAPH.items() for target in targets
              if _layer(target) > _layer(name)]
    assert not upward, "\n".join(upward)


def test_no_import_circle_between_modules():
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(name: str) -> None:
        state[name] = 1
        stack.append(name)
        for target in sorted(GRAPH[name]):
            if target.count(".") and target in GRAPH and GRAPH[target] is not None:
                if state.get(target) == 1:
                    cycle = stack[stack.index(target):] + [target]
                    pytest.fail("import circle: " + " -> ".join(cycle))
                if state.get(target) is None:
                    visit(target)
        stack.pop()
        state[name] = 2

    for name in sorted(GRAPH):
        if state.get(name) is None and name != "autofdp":
            visit(name)


def test_no_module_is_called_like_another_stage():
    stems = [path.stem for path in PACKAGE.rglob("*.py") if path.stem != "__init__"]
    assert len(stems) == len(set(stems)), sorted(s for s in stems if stems.count(s) > 1)
