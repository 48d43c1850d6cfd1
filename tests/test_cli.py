"""The commands' shared error boundary (``cascade_rl/cli.py``), as a user meets it: a bad input
makes ``python -m cascade_rl.<command>`` exit with code 2 after exactly one line on stderr,
``error: ...``, naming the key and the value, before any work and without writing anything.

Every case is a subprocess that stops before the work starts (a few seconds of imports each);
they all run at once, in one module-scoped fixture.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: case -> (command-line arguments after ``python -m``; ``{out}`` is the case's output dir,
#: strings the one error line must contain)
CASES = {
    "train": (["cascade_rl.train", "algo.lr=-1", "hydra.run.dir={out}"],
              ["algo.lr=-1"]),
    "train_unknown_key": (["cascade_rl.train", "+inner_loop.omgea_n=3", "hydra.run.dir={out}"],
                          ["inner_loop.omgea_n"]),
    "transfer": (["cascade_rl.transfer", "policy=/no/such/policy.pt", "inner_loop.omega_n=-1",
                  "hydra.run.dir={out}"], ["inner_loop.omega_n=-1"]),
    "transfer_multirun": (["cascade_rl.transfer", "-m", "inner_loop.omega_n=6,-2",
                           "hydra.sweep.dir={out}"], ["inner_loop.omega_n=-2"]),
    "sweep": (["cascade_rl.sweep", "grid.zeta=[0.5,-1]", "hydra.run.dir={out}"],
              ["grid.zeta=-1"]),
    "certify": (["cascade_rl.certify", "target_delta=1.5", "hydra.run.dir={out}"],
                ["target_delta=1.5"]),
    "main": (["cascade_rl.main", "--results", "{out}", "algo.lr=-1"], ["algo.lr=-1"]),
    "report": (["cascade_rl.report", "/no/such/dir", "--output", "{out}"], ["/no/such/dir"]),
}


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict:
    """case -> (completed process, its output dir), all cases run concurrently."""
    base = tmp_path_factory.mktemp("cli")
    env = {**os.environ, "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    procs = {}
    for case, (args, _) in CASES.items():
        out = base / case / "run"
        argv = [sys.executable, "-m", *(a.replace("{out}", str(out)) for a in args)]
        procs[case] = (subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True), out)
    done = {}
    for case, (proc, out) in procs.items():
        stdout, stderr = proc.communicate(timeout=180)
        done[case] = (subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr),
                      out)
    return done


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_error_line_and_exit_2(case, results):
    proc, out = results[case]
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    for text in CASES[case][1]:
        assert text in lines[0], (text, lines[0])
    # nothing written: neither the run dir (Hydra's .hydra/ included) nor any result file
    assert not out.exists() or not any(out.iterdir()), sorted(out.rglob("*"))


@pytest.mark.slow
def test_a_missing_policy_is_one_error_line_and_exit_2(tmp_path):
    """A bad file (not a config value) is reported the same way, before any rollout."""
    proc = subprocess.run(
        [sys.executable, "-m", "cascade_rl.sweep", f"policy={tmp_path / 'nope.pt'}",
         f"hydra.run.dir={tmp_path / 'run'}"],
        cwd=ROOT, capture_output=True, text=True, timeout=180,
        env={**os.environ, "WANDB_MODE": "disabled"})
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "nope.pt" in lines[0]
    assert not (tmp_path / "run" / "sweep.json").exists()
