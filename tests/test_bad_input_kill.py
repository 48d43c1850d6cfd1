"""A kill stops everything: SIGKILL or SIGTERM of a training multirun under
``hydra/launcher=joblib`` (and ``submitit_local``) ends its workers within seconds (each
watches the multirun's pid, :func:`cascade_rl.cli.watch_multirun`); no process is left (counted
by a tag in their environment), every job dir holds only whole files (atomic writes) and the
``.lock`` of the dead run; the same command again finishes every job (slow tier: real
processes, real kills).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from cli_helpers import ENV

pytestmark = pytest.mark.slow

ARGS = ["seed=0,1", "env.num_envs=4", "env.max_steps=20", "algo.epochs=2",
        "algo.minibatch_size=40", "eval.num_initial_states=4", "eval.every=1", "logger=none",
        "progress=false"]


def _tagged(tag: str) -> list[int]:
    """The pids whose environment holds ``tag`` (the multirun and everything it started)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if tag.encode() in (d / "environ").read_bytes():
                    out.append(int(d.name))
            except OSError:
                continue
    return out


def _start(root: Path, launcher: str, iterations: int, tag: str) -> subprocess.Popen:
    extra = ["hydra.launcher.n_jobs=2"] if launcher == "joblib" else []
    return subprocess.Popen(
        [sys.executable, "-m", "cascade_rl.train", "-m", f"hydra/launcher={launcher}", *extra,
         *ARGS, f"algo.iterations={iterations}", f"hydra.sweep.dir={root}"],
        env={**ENV, "KILL_TEST_TAG": tag}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True)


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs /proc")
@pytest.mark.parametrize("launcher, sig", [("joblib", signal.SIGKILL),
                                           ("joblib", signal.SIGTERM),
                                           ("submitit_local", signal.SIGKILL)])
def test_a_killed_multirun_leaves_no_process_and_a_rerun_finishes(launcher, sig, tmp_path):
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher" if launcher == "joblib"
                        else "hydra_plugins.hydra_submitit_launcher")
    tag, root = uuid.uuid4().hex, tmp_path / "multirun"
    proc = _start(root, launcher, 400, tag)
    t0 = time.time()
    while len(list(root.glob("*/.hydra/config.yaml"))) < 2:  # both jobs training
        assert proc.poll() is None and time.time() - t0 < 120, proc.stderr.read()
        time.sleep(0.2)
    time.sleep(1.0)
    assert len(_tagged(tag)) >= 3  # the multirun and its two workers at least
    proc.send_signal(sig)
    proc.wait(30)
    t_kill = time.time()
    while _tagged(tag) and time.time() - t_kill < 10:
        time.sleep(0.2)
    left = _tagged(tag)
    for pid in left:  # never leave them running, even when the test fails
        os.kill(pid, signal.SIGKILL)
    assert left == [], f"{len(left)} processes left 10 s after the kill"
    for job in ("0", "1"):
        assert not (root / job / "summary.json").exists()  # stopped, not finished
        assert not list((root / job).glob(".*.tmp"))  # no half-written file
    # the same command again: each job takes over its dead lock and finishes
    again = _start(root, launcher, 2, uuid.uuid4().hex)
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    for job in ("0", "1"):
        summary = json.loads((root / job / "summary.json").read_text())
        assert summary["iterations"] == 2
        assert not (root / job / ".lock").exists()
