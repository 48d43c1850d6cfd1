"""Runs every ```python block of docs/envs.md, in order, as one session."""

import re
from pathlib import Path

import pytest

from cascade_rl.plants.quadrotor import make_closed_loop_env

DOC = Path(__file__).resolve().parents[1] / "docs" / "envs.md"
FENCE = re.compile(r"^```python\n(.*?)^```$", re.S | re.M)


def python_blocks() -> list[tuple[int, str]]:
    """``(first line number, source)`` of each python block."""
    text = DOC.read_text()
    return [(text.count("\n", 0, m.start(1)) + 1, m.group(1)) for m in FENCE.finditer(text)]


def test_doc_has_code():
    assert len(python_blocks()) >= 8


@pytest.mark.slow
def test_doc_code_blocks_run():
    namespace: dict = {"__name__": "docs_envs"}
    for line, source in python_blocks():
        # pad with newlines so that tracebacks point at the line in docs/envs.md
        code = compile("\n" * (line - 1) + source, str(DOC), "exec")
        try:
            exec(code, namespace)
        except Exception as err:
            pytest.fail(f"the python block at docs/envs.md:{line} failed: {err!r}")


def test_doc_lists_every_closed_loop_key():
    text = DOC.read_text()
    td = make_closed_loop_env(2, seed=0).rollout(2)
    for key in td.keys(True, True):
        leaf = key[-1] if isinstance(key, tuple) else key
        assert f'"{leaf}"' in text, f"docs/envs.md does not describe {key!r}"
