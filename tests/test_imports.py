"""The package's import structure: importing cascade_rl (every module of it) registers nothing
in Hydra (the commands do that when they start), and no module of cascade_rl imports itself back
through others at import time (the module-level import graph is acyclic)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "cascade_rl"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _import_time_statements(body):
    """The import statements that run when the module is imported: the module body, also
    inside ``if``/``try``/``with`` and class bodies, not in functions or ``if TYPE_CHECKING``."""
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If):
            if not (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"
                    or isinstance(node.test, ast.Attribute) and node.test.attr == "TYPE_CHECKING"):
                yield from _import_time_statements(node.body)
            yield from _import_time_statements(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody,
                          *(h.body for h in node.handlers)):
                yield from _import_time_statements(block)
        elif isinstance(node, (ast.With, ast.ClassDef)):
            yield from _import_time_statements(node.body)


def _imports(name: str, path: Path) -> set[str]:
    """The cascade_rl modules that importing ``name`` executes (directly): each imported module
    and its packages (their ``__init__`` runs too), except ``name``'s own packages."""
    is_package = path.name == "__init__.py"
    targets = set()
    for node in _import_time_statements(ast.parse(path.read_text()).body):
        if isinstance(node, ast.Import):
            found = [a.name for a in node.names]
        else:
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[:len(base) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            found = [module] + [f"{module}.{a.name}" for a in node.names]
        for target in found:
            if target in MODULES:
                targets.add(target)
                targets.update(a for a in _ancestors(target) if a in MODULES)
    own = set(_ancestors(name)) | {name}
    return targets - own


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` (a path that returns to its start), or ``None``."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        state[node] = "done"
        stack.pop()
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_the_import_graph_sees_relative_and_package_imports():
    graph = {name: _imports(name, path) for name, path in MODULES.items()}
    # a few edges every layout has (so the graph is not trivially empty)
    assert "cascade_rl.config.checks" in graph["cascade_rl.plants.base"]
    assert "cascade_rl.config" in graph["cascade_rl.plants.base"]  # the package __init__ runs
    assert "cascade_rl.cli" in graph["cascade_rl.train"]


def test_module_level_imports_are_acyclic():
    graph = {name: _imports(name, path) for name, path in MODULES.items()}
    cycle = _cycle(graph)
    assert cycle is None, "import cycle at module level: " + " -> ".join(cycle)


@pytest.fixture(scope="module")
def imported_everything() -> dict:
    """In a fresh interpreter: import every cascade_rl module, then report what Hydra and
    OmegaConf hold."""
    code = f"""
import importlib, json
for name in {sorted(MODULES)!r}:
    importlib.import_module(name)
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf
print(json.dumps({{"repo": sorted(ConfigStore.instance().repo),
                   "resolver": OmegaConf.has_resolver("cascade_gains")}}))
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_importing_the_package_registers_nothing_in_hydra(imported_everything):
    from cascade_rl.config.settings import SCHEMAS

    repo = imported_everything["repo"]
    assert not [k for k in repo if k.removesuffix(".yaml") in SCHEMAS], repo
    assert "train_schema.yaml" not in repo and "train_schema" not in repo
    assert not imported_everything["resolver"]  # the commands' job-dir resolver, likewise
