"""Shared helpers of the command-line tests: run ``python -m cascade_rl.<cmd>`` subprocesses
(several at once: most of their time is imports) and read their ``error:`` lines."""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

#: Environment of every subprocess: offline tracking, one thread (the machine is shared).
ENV = {**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true", "OMP_NUM_THREADS": "1",
       "HYDRA_FULL_ERROR": "0", "PYTHONWARNINGS": "ignore"}


@dataclass
class Result:
    args: list[str]
    returncode: int
    stdout: str
    stderr: str

    @property
    def errors(self) -> list[str]:
        """The ``error:`` lines of stderr."""
        return [ln for ln in self.stderr.splitlines() if ln.startswith("error:")]

    def explain(self) -> str:
        return (f"{' '.join(self.args)} -> {self.returncode}\n--- stdout\n{self.stdout[-3000:]}"
                f"\n--- stderr\n{self.stderr[-3000:]}")


def popen(module: str, args: list[str], cwd: str | Path, **kw) -> subprocess.Popen:
    """Starts ``python -m <module> <args>`` in ``cwd`` (stdout/stderr piped, text)."""
    return subprocess.Popen([sys.executable, "-m", module, *map(str, args)], cwd=cwd, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def run_cli(module: str, args: list[str], cwd: str | Path, timeout: float = 240) -> Result:
    """Runs ``python -m <module> <args>`` to the end."""
    proc = subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=timeout)
    return Result([module, *map(str, args)], proc.returncode, proc.stdout, proc.stderr)


def run_many(cases: dict[str, tuple[str, list[str]]], cwd: str | Path,
             workers: int = 3) -> dict[str, Result]:
    """Runs each ``name -> (module, args)`` concurrently (``workers`` at a time)."""
    with ThreadPoolExecutor(workers) as pool:
        futures = {k: pool.submit(run_cli, m, a, cwd) for k, (m, a) in cases.items()}
        return {k: f.result() for k, f in futures.items()}


def assert_one_error(result: Result, *needles: str) -> str:
    """Exit code 2, exactly one ``error:`` line, no traceback, and each needle in that line."""
    assert result.returncode == 2, result.explain()
    assert len(result.errors) == 1, result.explain()
    assert "Traceback" not in result.stderr, result.explain()
    line = result.errors[0]
    for needle in needles:
        assert needle in line, f"{needle!r} not in {line!r}\n{result.explain()}"
    return line


def tiny_sweep_doc() -> dict:
    """A ``sweep.json`` document computed in process: a 2 x 2 grid, 16 initial conditions x 30
    steps, an untrained test policy."""
    import tempfile

    from policy_helpers import SMALL, save_test_policy

    from cascade_rl.config.settings import compose_settings
    from cascade_rl.evaluation import jobs
    from cascade_rl.policy.file import load_eval_policy

    with tempfile.TemporaryDirectory() as d:
        policy = save_test_policy(Path(d) / "p.pt")
        cfg = compose_settings("sweep", [f"policy={policy}", *SMALL, "grid.omega_n=[2,6]",
                                         "grid.zeta=[0.3,0.7]"])
        return jobs.sweep(cfg, d, load_eval_policy(policy, env=cfg.env))
