"""Invariants of the code base read from its source: outside ``cascade_rl/plants/`` nothing
branches on a built-in plant's or gain's name (a plant is whatever declares itself), and no test
skips from inside a loop (a skip there hides the assertions of the iterations after it)."""

from __future__ import annotations

import ast
from pathlib import Path

from cascade_rl.plants import BUILTIN, get_plant

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "cascade_rl"


def _builtin_names() -> set[str]:
    names = set(BUILTIN)
    for short in BUILTIN:
        plant = get_plant(short)
        names |= {plant.name, *plant.gain_names}
    return names


def _constants(node: ast.AST) -> list[str]:
    """The string constants of ``node``: itself, or the elements of a list/tuple/set literal."""
    items = node.elts if isinstance(node, (ast.List, ast.Tuple, ast.Set)) else [node]
    return [i.value for i in items if isinstance(i, ast.Constant) and isinstance(i.value, str)]


def name_branches(source: str, names: set[str]) -> list[tuple[int, str]]:
    """``(line, name)`` of each comparison, ``match`` case or dict-literal key on one of
    ``names`` in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
        elif isinstance(node, ast.MatchValue):
            operands = [node.value]
        elif isinstance(node, ast.Dict):
            operands = [k for k in node.keys if k is not None]
        else:
            continue
        found += [(node.lineno if hasattr(node, "lineno") else operands[0].lineno, c)
                  for o in operands for c in _constants(o) if c in names]
    return found


def test_nothing_outside_plants_branches_on_a_builtin_name():
    names = _builtin_names()
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if (PACKAGE / "plants") in path.parents:
            continue
        found += [f"{path.relative_to(ROOT)}:{line}: {name!r}"
                  for line, name in name_branches(path.read_text(), names)]
    assert not found, ("code outside cascade_rl/plants/ branches on a built-in plant's or "
                       "gain's name (let the plant declare what differs): " + "; ".join(found))


def test_a_branch_on_a_name_is_seen():
    names = {"quadrotor", "omega_n", "zeta"}
    source = ("if names == ['omega_n', 'zeta']:\n    pass\n"
              "x = 'omega_n' in g\n"
              "d = {'quadrotor': 1}\n"
              "match p:\n    case 'quadrotor':\n        pass\n"
              "label = 'quadrotor'\nrow['omega_n'] += 1\n")
    assert sorted(name_branches(source, names)) == [
        (1, "omega_n"), (1, "zeta"), (3, "omega_n"), (4, "quadrotor"), (6, "quadrotor")]


def skips_in_loops(source: str) -> list[int]:
    """Lines of each ``pytest.skip(...)`` / ``skip(...)`` call inside a ``for``/``while`` body."""
    found = []

    def visit(node, in_loop):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
            if name == "skip" and in_loop:
                found.append(node.lineno)
        for child in ast.iter_child_nodes(node):
            inner = in_loop or isinstance(node, (ast.For, ast.AsyncFor, ast.While))
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                inner = False  # a function defined in a loop skips when called
            visit(child, inner)

    visit(ast.parse(source), False)
    return found


def test_no_test_skips_inside_a_loop():
    found = [f"{path.relative_to(ROOT)}:{line}" for path in sorted((ROOT / "tests").glob("*.py"))
             for line in skips_in_loops(path.read_text())]
    assert not found, ("a skip inside a loop hides the assertions after it (check up front, or "
                       "assert): " + ", ".join(found))


def test_a_skip_in_a_loop_is_seen():
    source = ("import pytest\nfor x in xs:\n    if x is None:\n        pytest.skip('no')\n"
              "    assert x\npytest.skip('fine here')\n")
    assert skips_in_loops(source) == [4]


def private_imports(source: str) -> list[tuple[int, str]]:
    """``(line, name)`` of each private name (``_x``, not a dunder) imported from a cascade_rl
    module."""
    return [(node.lineno, a.name) for node in ast.walk(ast.parse(source))
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("cascade_rl")
            for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]


def test_no_private_helper_is_imported_across_the_library():
    found = [f"{path.relative_to(ROOT)}:{line}: {name}" for path in sorted(PACKAGE.rglob("*.py"))
             for line, name in private_imports(path.read_text())]
    assert not found, ("a private helper imported by another module (make it public where it "
                       "is defined, or move it): " + "; ".join(found))


def test_a_private_import_is_seen():
    source = ("from cascade_rl.reporting.table import Table, _axes\n"
              "from cascade_rl.safety.fit import __all__ as _fit\n"
              "from cascade_rl.config.checks import fail as _fail\n")
    assert private_imports(source) == [(1, "_axes")]
