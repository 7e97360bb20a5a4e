"""Dependency direction: ``core`` imports no backend, perception, policy or plugin module."""

from __future__ import annotations

import ast
from pathlib import Path

import rodforesight.core

FORBIDDEN = ("rodforesight.backends", "rodforesight.perception", "rodforesight.policies", "backends",
             "perception", "policies", "plugins")


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append(node.module)
        elif isinstance(node, ast.ImportFrom) and node.level > 0 and node.module:
            names.append("." * node.level + node.module)
    return names


def test_core_imports_no_implementation():
    core_dir = Path(rodforesight.core.__file__).parent
    offenders = []
    for path in core_dir.rglob("*.py"):
        depth = len(path.relative_to(core_dir).parts)
        for name in _imports(path):
            if name.startswith("."):
                dots = len(name) - len(name.lstrip("."))
                if dots > depth:  # climbs out of core
                    offenders.append(f"{path.name}: {name}")
                continue
            if name.split(".")[0] in FORBIDDEN[3:] or name.startswith(FORBIDDEN[:3]):
                offenders.append(f"{path.name}: {name}")
    assert not offenders, offenders
    assert len(list(core_dir.rglob("*.py"))) > 5
