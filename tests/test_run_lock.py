"""One run per run dir, and ``resume=true`` continues only the same run (issue 12, items 3, 6).

``cascade_rl.training.run_lock.RunLock`` keeps ``RUN/.lock`` with the owner's pid: a second
training in the same ``hydra.run.dir`` while the first is alive exits 2 naming the dir and the
pid; a lock whose process is gone (a killed run) is taken over. ``resume=true`` compares the
checkpoint's config with the new one and refuses a changed seed, network, plant or env,
listing the keys, unless ``resume_allow_changes=true``; ``checkpoint=`` naming a policy file or
a directory is refused. After a kill and a resume the CSV log has each step once.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from cli_helpers import assert_one_error, popen, run_cli
from policy_helpers import SMALL_TRAIN, save_test_policy, small_train_cfg

from cascade_rl import train
from cascade_rl.config.settings import compose
from cascade_rl.policy.file import load_checkpoint
from cascade_rl.training.run import run
from cascade_rl.training.run_lock import RunDirBusy, RunLock


# ---------------------------------------------------------------------------------- the lock
def test_a_live_owner_keeps_the_dir_and_a_dead_one_does_not(tmp_path):
    other = subprocess.Popen(["sleep", "30"])
    try:
        (tmp_path / ".lock").write_text(str(other.pid))
        with pytest.raises(RunDirBusy) as info:
            RunLock(tmp_path).acquire()
        assert str(tmp_path) in str(info.value) and str(other.pid) in str(info.value)
        assert (tmp_path / ".lock").read_text() == str(other.pid)  # left alone
    finally:
        other.kill()
        other.wait()
    # the owner is gone now: a stale lock, taken over
    with RunLock(tmp_path):
        assert (tmp_path / ".lock").read_text() == str(os.getpid())
    assert not (tmp_path / ".lock").exists()
    (tmp_path / ".lock").write_text("garbage")  # unreadable: stale too
    with RunLock(tmp_path):
        assert (tmp_path / ".lock").read_text() == str(os.getpid())


# -------------------------------------------------------------------------- resume config
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished 2-iteration run (its dir holds checkpoint.pt and policy.pt)."""
    run_dir = tmp_path_factory.mktemp("finished")
    run(small_train_cfg(), run_dir)
    return run_dir


def _train_in_process(run_dir, overrides, capsys):
    code = train.run_from_config(compose("train", [*SMALL_TRAIN, *overrides]), run_dir)
    return code, [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]


@pytest.mark.parametrize("change, keys", [
    ("seed=1", ["seed: 0 -> 1"]),
    ("actor.hidden=[32]", ["actor.hidden"]),
    ("env=motor_cart", ["env.plant: 'quadrotor' -> 'motor_cart'"]),
    ("env.num_envs=8", ["env.num_envs: 4 -> 8"]),
])
def test_resume_refuses_a_changed_config_listing_the_keys(finished_run, capsys, change, keys):
    code, errors = _train_in_process(finished_run, ["resume=true", change], capsys)
    assert code == 2 and len(errors) == 1, errors
    assert "resume=true" in errors[0] and "resume_allow_changes=true" in errors[0]
    assert str(finished_run / "checkpoint.pt") in errors[0]
    for key in keys:
        assert key in errors[0], errors[0]
    assert not (finished_run / ".lock").exists(), "a refused resume leaves the dir free"


def test_resume_allow_changes_continues(finished_run, tmp_path, capsys):
    run_dir = tmp_path / "copy"
    run_dir.mkdir()
    (run_dir / "checkpoint.pt").write_bytes((finished_run / "checkpoint.pt").read_bytes())
    code, errors = _train_in_process(
        run_dir, ["resume=true", "seed=1", "resume_allow_changes=true", "algo.iterations=3"],
        capsys)
    assert code == 0 and not errors
    assert load_checkpoint(run_dir / "checkpoint.pt")["iteration"] == 3
    # a network that does not fit is still refused, naming the file
    code, errors = _train_in_process(
        run_dir, ["resume=true", "actor.hidden=[8]", "resume_allow_changes=true"], capsys)
    assert code == 2 and len(errors) == 1 and "does not fit this run" in errors[0], errors


def test_checkpoint_must_be_a_checkpoint_file(finished_run, tmp_path, capsys):
    code, errors = _train_in_process(tmp_path / "a", [f"checkpoint={finished_run / 'policy.pt'}"],
                                     capsys)
    assert code == 2 and len(errors) == 1 and "is a policy file" in errors[0], errors
    assert str(finished_run / "policy.pt") in errors[0]
    code, errors = _train_in_process(tmp_path / "b", [f"checkpoint={finished_run}"], capsys)
    assert code == 2 and len(errors) == 1 and "is a directory" in errors[0], errors
    policy = save_test_policy(tmp_path / "other_policy.pt")
    code, errors = _train_in_process(tmp_path / "c", [f"checkpoint={policy}"], capsys)
    assert code == 2 and "is a policy file" in errors[0], errors


# ------------------------------------------------------------ two runs, a kill, a resume
def _steps(run_dir: Path) -> dict[str, list[int]]:
    """Per CSV scalar file, the logged steps in order."""
    out = {}
    for path in sorted((run_dir / "csv" / "train" / "scalars").glob("*.csv")):
        with open(path) as f:
            out[path.name] = [int(row[0]) for row in csv.reader(f) if row and
                              row[0].lstrip("-").isdigit()]
    return out


def test_one_run_per_dir_and_a_killed_run_resumes_logging_each_step_once(tmp_path):
    run_dir = tmp_path / "run"
    every = 5
    base = [*SMALL_TRAIN, "env.max_steps=60", "algo.epochs=1", "logger=csv", "eval.every=50",
            f"checkpoint_every={every}", f"hydra.run.dir={run_dir}"]
    first = popen("cascade_rl.train", [*[a for a in base if not a.startswith("algo.iter")],
                                       "algo.iterations=100000"], tmp_path)

    def last_step() -> int:  # the last step every CSV file has
        steps = _steps(run_dir)
        return min((v[-1] if v else -1) for v in steps.values()) if steps else -1

    def wait_for(condition, what):
        deadline = time.monotonic() + 120
        while not condition():
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, what
            time.sleep(0.01)

    try:
        wait_for(lambda: (run_dir / "checkpoint.pt").exists(), "a checkpoint")
        second = run_cli("cascade_rl.train", base, tmp_path)
        assert_one_error(second, str(run_dir), str(first.pid), "in use")
        assert first.poll() is None, "the refused run must not disturb the first"
        # kill it just after it logged the step of its last checkpoint (iteration k * every;
        # the next checkpoint is every - 1 iterations away): the log has a step past it
        wait_for(lambda: last_step() >= every and last_step() % every == 0, "a step to kill at")
    finally:
        first.send_signal(signal.SIGKILL)
        first.communicate()
    assert (run_dir / ".lock").read_text() == str(first.pid)  # left behind by the kill
    done = load_checkpoint(run_dir / "checkpoint.pt")["iteration"]
    logged = _steps(run_dir)
    assert any(max(v) >= done for v in logged.values()), "steps past the checkpoint were logged"

    resumed = run_cli("cascade_rl.train", [*base, "resume=true", f"algo.iterations={done + 2}"],
                      tmp_path)
    assert resumed.returncode == 0, resumed.explain()
    assert f"resumed from {run_dir / 'checkpoint.pt'} at iteration {done}" in resumed.stdout
    assert not (run_dir / ".lock").exists()
    after = _steps(run_dir)
    assert after and set(after) >= set(logged)
    for name, steps in after.items():
        if name.startswith("eval"):
            continue  # evaluated every 50 iterations only
        assert steps == list(range(done + 2)), (name, steps)
