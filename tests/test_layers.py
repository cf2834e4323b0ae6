"""The package's layers point down only: no module imports from a layer above its own.

The order, bottom to top, is the one the README's layout section states.  A
package may import its own modules and those of any lower layer; packages on
the same layer do not import each other, so each layer can be read (and
tested) with only the ones beneath it.  Imports inside functions count too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "glaam"

#: Bottom to top.  ``glaam`` is the package's own ``__init__`` (the API entry points).
LAYERS = (
    ("errors", "_version", "numerics"),
    ("io",),
    ("candide",),
    ("gl",),
    ("warp", "render"),
    ("texture", "detect", "adapt", "synth"),
    ("eval", "fap"),
    ("activemodel",),
    ("training",),
    ("tracking",),
    ("outputs", "person"),
    ("bench",),
    ("pipeline",),
    ("commands",),
    ("cli",),
    ("__main__", "glaam"),
)
LEVEL = {name: k for k, names in enumerate(LAYERS) for name in names}


def _part(module: str) -> str:
    """``glaam.tracking.video`` -> ``tracking``; ``glaam`` -> ``glaam``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "glaam"


def _imports(path: Path) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module] if node.module != "glaam" else [f"glaam.{a.name}" for a in node.names]
            found += [(node.lineno, n) for n in names if n.split(".")[0] == "glaam"]
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "glaam"]
    return found


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        yield path, ".".join(parts)


def test_every_package_has_a_layer():
    parts = {_part(module) for _, module in _modules()}
    assert parts <= set(LEVEL), f"give these a layer in LAYERS and the README: {sorted(parts - set(LEVEL))}"


@pytest.mark.parametrize("path, module", list(_modules()), ids=lambda x: x if isinstance(x, str) else None)
def test_imports_point_down(path, module):
    own = _part(module)
    up = [f"{path.name}:{line} imports {name} ({_part(name)}: layer {LEVEL.get(_part(name))} "
          f"above or beside {own}: layer {LEVEL[own]})"
          for line, name in _imports(path)
          if _part(name) != own and LEVEL.get(_part(name), 99) >= LEVEL[own]]
    assert not up, "\n".join(up)
