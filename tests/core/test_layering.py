"""Dependency direction: ``core`` imports no implementation, and its rooms import only the rooms below them.

The contracts (the modules at ``core/`` itself) import no room; ``rollout`` and ``data`` sit on the
contracts (a collection drives rollouts, a rollout may record into a store); ``physics`` on the contracts
alone; ``learning`` on the contracts and ``data``; ``testing`` (installed as ``rodforesight.testing``, the
public conformance checks and test inputs) on the contracts, ``rollout``, ``data`` and ``learning``;
``scaffold`` (the templates of ``rodforesight plugin new``) on the contracts alone; ``evaluation`` on
everything but the CLI, ``testing`` and ``scaffold``; ``cli`` on all.
"""

from __future__ import annotations

import ast
from pathlib import Path

import rodforesight.core

FORBIDDEN = ("rodforesight.backends", "rodforesight.perception", "rodforesight.policies", "backends",
             "perception", "policies", "plugins")
ROOMS = ("rollout", "data", "physics", "learning", "testing", "scaffold", "evaluation", "cli")
ALLOWED = {
    "": set(),
    "rollout": {"data"},
    "data": {"rollout"},
    "physics": set(),
    "learning": {"data"},
    "testing": {"rollout", "data", "learning"},
    "scaffold": set(),
    "evaluation": {"rollout", "data", "learning", "physics"},
    "cli": set(ROOMS),
}
#: rooms installed under another import name (setup.py): core/testing is rodforesight.testing
INSTALLED_AS = {"testing": "rodforesight.testing"}
CORE_DIR = Path(rodforesight.core.__file__).parent


def _canonical(name: str) -> str:
    """``rodforesight.testing.x`` -> ``rodforesight.core.testing.x``: the room's name in the source tree."""
    for room, installed in INSTALLED_AS.items():
        if name == installed or name.startswith(installed + "."):
            return f"rodforesight.core.{room}{name[len(installed):]}"
    return name


def _imports(path: Path) -> list[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved, installed names mapped)."""
    tree = ast.parse(path.read_text())
    package = ["rodforesight", "core", *path.relative_to(CORE_DIR).parts[:-1]]
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                names.append(node.module or "")
            else:
                base = package[: len(package) - node.level + 1]
                names.append(".".join(base + ([node.module] if node.module else [])))
    return [_canonical(n) for n in names]


def _room(path: Path) -> str:
    parts = path.relative_to(CORE_DIR).parts
    return parts[0] if len(parts) > 1 else ""


def test_core_imports_no_implementation():
    offenders = []
    for path in CORE_DIR.rglob("*.py"):
        for name in _imports(path):
            if not name.startswith("rodforesight.core") and (
                name.split(".")[0] in FORBIDDEN[3:] or name.startswith(FORBIDDEN[:3])
            ):
                offenders.append(f"{path.relative_to(CORE_DIR)}: {name}")
            if name.startswith("rodforesight.") and not name.startswith("rodforesight.core"):
                offenders.append(f"{path.relative_to(CORE_DIR)}: {name}")
    assert not offenders, offenders
    assert len(list(CORE_DIR.rglob("*.py"))) > 5


def test_rooms_import_only_the_rooms_below():
    offenders = []
    for path in CORE_DIR.rglob("*.py"):
        room = _room(path)
        for name in _imports(path):
            parts = name.split(".")
            if parts[:2] != ["rodforesight", "core"] or len(parts) < 3 or parts[2] not in ROOMS:
                continue
            target = parts[2]
            if target != room and target not in ALLOWED[room]:
                offenders.append(f"{path.relative_to(CORE_DIR)} ({room or 'contracts'}) imports {name}")
    assert not offenders, offenders


def test_the_testing_room_is_installed_as_rodforesight_testing():
    import rodforesight.testing

    assert Path(rodforesight.testing.__file__).parent == CORE_DIR / "testing"
    assert _canonical("rodforesight.testing.decision") == "rodforesight.core.testing.decision"


def test_a_contract_importing_the_testing_room_is_caught(monkeypatch):
    fake = CORE_DIR / "policy.py"
    monkeypatch.setattr(Path, "read_text", lambda self, *a, **k: "import rodforesight.testing\n" if self == fake
                        else "")
    parts = _imports(fake)[0].split(".")
    assert parts[2] == "testing" and parts[2] not in ALLOWED[_room(fake)]


def test_the_layering_check_sees_a_violation(tmp_path, monkeypatch):
    """The scanner resolves relative imports: a contract climbing into a room is caught."""
    fake = CORE_DIR / "task.py"
    src = "from .rollout.env import InsertionEnv\nfrom ..backends import cosserat\n"
    monkeypatch.setattr(Path, "read_text", lambda self, *a, **k: src if self == fake else "")
    names = _imports(fake)
    assert "rodforesight.core.rollout.env" in names and "rodforesight.backends" in names


def test_the_contracts_import_each_other_without_a_cycle():
    """The modules at ``core/`` form a DAG, counting imports inside functions too: a cycle (cases ->
    materials -> registry -> config -> cases) means no module of it can be understood or loaded alone."""
    modules = {p.stem: p for p in CORE_DIR.glob("*.py") if p.stem != "__init__"}
    edges = {}
    for name, path in modules.items():
        targets = {n.split(".")[2] for n in _imports(path) if n.startswith("rodforesight.core.") and n.count(".") >= 2}
        edges[name] = sorted(t for t in targets if t in modules and t != name)
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in edges[node]:
            if state.get(nxt) == 1:
                return [*trail, node, nxt]
            if nxt not in state and (found := visit(nxt, [*trail, node])):
                return found
        state[node] = 2
        return None

    for start in sorted(modules):
        if start not in state and (cycle := visit(start, [])):
            raise AssertionError(" -> ".join(cycle[cycle.index(cycle[-1]):]))
    assert edges["cases"] == ["errors", "materials"] and "registry" not in edges["materials"]
