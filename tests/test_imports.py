"""The package's import structure: importing cascade_rl (every module of it) registers nothing
in Hydra (the commands do that when they start), no module of cascade_rl imports itself back
through others at import time (the module-level import graph is acyclic), and the layers run one
way: no import, function-local ones included, reaches a layer above its module's
(``docs/concepts.md``, "Layers")."""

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


def _imports(name: str, path: Path, nodes=None) -> set[str]:
    """The cascade_rl modules that importing ``name`` executes (directly): each imported module
    and its packages (their ``__init__`` runs too), except ``name``'s own packages. ``nodes``:
    the import statements to read (default: those that run at import time)."""
    is_package = path.name == "__init__.py"
    targets = set()
    if nodes is None:
        nodes = _import_time_statements(ast.parse(path.read_text()).body)
    for node in nodes:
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


#: The layers, bottom to top: each a name and the modules it holds, every one listed: a name is
#: that module only, ``pkg.*`` the package ``pkg`` and every module under it (the longest match
#: decides). A module may import its own layer and those below; a module matching no entry
#: fails :func:`test_every_module_has_a_layer`.
LAYERS = (
    ("foundation", ("cascade_rl.config.*", "cascade_rl.io", "cascade_rl.validation",
                    "cascade_rl.tracking")),
    ("parts", ("cascade_rl.transforms.*", "cascade_rl.safety.*", "cascade_rl.objectives.*")),
    ("envs", ("cascade_rl.envs.*",)),
    ("plants", ("cascade_rl.plants.*",)),
    ("policy", ("cascade_rl.policy.*",)),
    ("evaluation", ("cascade_rl.evaluation.*",)),
    ("training", ("cascade_rl.training.*",)),
    ("reporting", ("cascade_rl.reporting.*",)),
    ("entry points", ("cascade_rl", "cascade_rl.cli", "cascade_rl.config.settings",
                      "cascade_rl.config.reference", "cascade_rl.train", "cascade_rl.transfer",
                      "cascade_rl.sweep", "cascade_rl.certify", "cascade_rl.report",
                      "cascade_rl.main", "cascade_rl.ladder")),
)
#: Imports a layer allows that a module must still not make: the tensor step asks each
#: transform for its part (``_tensor_step``) and imports none of them.
FORBIDDEN = {"cascade_rl.envs.step": ("cascade_rl.transforms",)}


def _layer(name: str) -> int:
    """The index in :data:`LAYERS` of module ``name`` (its longest matching entry)."""
    best, found = -1, None
    for i, (_, entries) in enumerate(LAYERS):
        for entry in entries:
            package = entry.removesuffix(".*")
            matches = name == package or (entry.endswith(".*") and name.startswith(package + "."))
            if matches and len(package) > best:
                best, found = len(package), i
    if found is None:
        raise KeyError(f"{name} is in no layer of LAYERS: place it")
    return found


def _all_imports(name: str, path: Path, packages: dict[str, Path] = MODULES) -> set[str]:
    """The cascade_rl modules ``name`` imports anywhere (module level, functions, methods,
    ``TYPE_CHECKING`` blocks), as :func:`_imports` names them, and those its packages'
    ``__init__`` (from ``packages``) import at import time: importing ``name`` runs them first,
    the package root's included."""
    tree = ast.parse(path.read_text())
    nodes = [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]
    found = _imports(name, path, nodes)
    for package in _ancestors(name):
        if package in packages:
            found |= _imports(package, packages[package]) - set(_ancestors(name)) - {name}
    return found


def _violations(modules: dict[str, Path], packages: dict[str, Path] = MODULES) -> list[str]:
    """Every import that runs up a layer or is in :data:`FORBIDDEN`, as ``a -> b`` lines."""
    found = []
    for name, path in modules.items():
        here = _layer(name)
        for target in sorted(_all_imports(name, path, packages)):
            there = _layer(target)
            if there > here:
                found.append(f"{name} ({LAYERS[here][0]}) -> {target} ({LAYERS[there][0]})")
            elif any(target == f or target.startswith(f + ".") for f in FORBIDDEN.get(name, ())):
                found.append(f"{name} -> {target} (forbidden)")
    return found


def test_every_module_has_a_layer():
    unplaced = []
    for name in MODULES:
        try:
            _layer(name)
        except KeyError:
            unplaced.append(name)
    assert not unplaced, unplaced


def test_a_module_in_no_layer_is_refused():
    assert _layer("cascade_rl.config.checks") == 0 and _layer("cascade_rl") == len(LAYERS) - 1
    for name in ("cascade_rl.helpers", "cascade_rl.evaluationx", "cascade_rlx"):
        with pytest.raises(KeyError, match="in no layer"):
            _layer(name)


def test_layers_run_one_way():
    assert _violations(MODULES) == []


def test_the_package_root_import_counts_for_every_module(tmp_path):
    """Importing any module runs ``cascade_rl/__init__`` first: an eager import there is an
    import of every module (a root importing the policy file puts it under the config)."""
    root = tmp_path / "__init__.py"
    root.write_text(MODULES["cascade_rl"].read_text()
                    + "\nfrom cascade_rl.policy.file import load_policy  # noqa\n")
    packages = {**MODULES, "cascade_rl": root}
    found = _violations({"cascade_rl.config.checks": MODULES["cascade_rl.config.checks"]},
                        packages)
    assert "cascade_rl.config.checks (foundation) -> cascade_rl.policy.file (policy)" in found


def test_a_function_local_import_up_a_layer_is_caught(tmp_path):
    """The check sees an import inside a function: a copy of the evaluation rollout that
    imports the trainer lazily (the cycle the policy package removed) is refused."""
    source = MODULES["cascade_rl.evaluation.rollout"].read_text()
    broken = tmp_path / "rollout.py"
    broken.write_text(source + "\n\ndef _late():\n"
                      "    from cascade_rl.training.trainer import PPOLagrangianTrainer\n"
                      "    return PPOLagrangianTrainer\n")
    assert _violations({"cascade_rl.evaluation.rollout": broken}) == [
        "cascade_rl.evaluation.rollout (evaluation) -> cascade_rl.training (training)",
        "cascade_rl.evaluation.rollout (evaluation) -> cascade_rl.training.trainer (training)"]
    step = tmp_path / "step.py"  # and the tensor step importing a transform it should ask
    step.write_text(MODULES["cascade_rl.envs.step"].read_text()
                    + "\nfrom cascade_rl.transforms.shaping import GoalShaping\n")
    assert "cascade_rl.envs.step -> cascade_rl.transforms.shaping (forbidden)" in _violations(
        {"cascade_rl.envs.step": step})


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
