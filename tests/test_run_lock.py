"""One run per run dir, and ``resume=true`` continues only the same run.

``cascade_rl.training.run_lock.RunLock`` holds an exclusive ``flock`` on ``RUN/.lock`` for the
run's life (the file holds the owner's pid, for the message): a second training in the same
``hydra.run.dir`` while the first is alive exits 2 naming the dir and the pid, and leaves the
first run's ``.hydra`` record as it was; the lock of a killed process is gone with it, so its
file is taken over, whatever it holds. Two processes racing for one dir: exactly one wins, every
time. A lock path that is a directory, a symlink or too big to be a lock file is a named error.
``resume=true`` compares the checkpoint's config with the new one and refuses a changed seed,
network, plant or env, listing the keys, unless ``resume_allow_changes=true``; ``checkpoint=``
naming a policy file or a directory is refused. After a kill and a resume the CSV log has each
step once.
"""

from __future__ import annotations

import csv
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_helpers import assert_one_error, popen, run_cli
from policy_helpers import SMALL_TRAIN, save_test_policy, small_train_cfg

from cascade_rl import train
from cascade_rl.config.settings import compose
from cascade_rl.policy.file import load_checkpoint
from cascade_rl.training.run import run
from cascade_rl.training.run_lock import RunDirBusy, RunLock, check_run_dir_free

_HOLD = ("import sys, time\nfrom cascade_rl.training.run_lock import RunLock\n"
         "RunLock(sys.argv[1]).acquire()\nprint('held', flush=True)\ntime.sleep(60)\n")


# ---------------------------------------------------------------------------------- the lock
@pytest.mark.slow
def test_a_live_owner_keeps_the_dir_and_a_dead_one_does_not(tmp_path):
    other = subprocess.Popen([sys.executable, "-c", _HOLD, str(tmp_path)],
                             stdout=subprocess.PIPE, text=True)
    try:
        assert other.stdout.readline().strip() == "held"
        for attempt in (lambda: RunLock(tmp_path).acquire(),
                        lambda: check_run_dir_free(tmp_path)):
            with pytest.raises(RunDirBusy) as info:
                attempt()
            assert str(tmp_path) in str(info.value) and str(other.pid) in str(info.value)
        assert (tmp_path / ".lock").read_text() == str(other.pid)  # left alone
    finally:
        other.kill()
        other.wait()
    # the owner is gone, and its lock with it: the file is taken over
    check_run_dir_free(tmp_path)
    with RunLock(tmp_path):
        assert (tmp_path / ".lock").read_text() == str(os.getpid())
        with RunLock(tmp_path):  # re-entrant within a process
            pass
        assert (tmp_path / ".lock").exists()
    assert not (tmp_path / ".lock").exists()
    for content in ("garbage", "99999999999999999999", "-5", ""):  # no flock on it: free
        (tmp_path / ".lock").write_text(content)
        with RunLock(tmp_path):
            assert (tmp_path / ".lock").read_text() == str(os.getpid())


@pytest.mark.parametrize("make, what", [
    (lambda p: p.mkdir(), "is a directory"),
    (lambda p: p.symlink_to("/dev/null"), "is a symlink"),
    (lambda p: os.mkfifo(p), "not a regular file"),
    (lambda p: p.write_text("1" * 1000), "1000-byte file"),
])
def test_a_lock_path_that_is_not_a_lock_file_is_a_named_error(tmp_path, make, what):
    make(tmp_path / ".lock")
    for attempt in (lambda: RunLock(tmp_path).acquire(), lambda: check_run_dir_free(tmp_path)):
        with pytest.raises(RunDirBusy) as info:
            attempt()
        assert str(tmp_path / ".lock") in str(info.value) and what in str(info.value)


def _race(run_dir, barrier, results):
    barrier.wait()
    try:
        RunLock(run_dir).acquire()
        results.put("won")
    except RunDirBusy:
        results.put("busy")
    barrier.wait()  # hold until both have tried


@pytest.mark.slow
def test_two_processes_racing_for_a_dir_exactly_one_wins_every_time(tmp_path):
    ctx = multiprocessing.get_context("fork")
    for trial in range(100):
        run_dir = tmp_path / str(trial)
        if trial % 2:
            (run_dir).mkdir()
            (run_dir / ".lock").write_text("12345")  # a stale file to take over, half the time
        barrier, results = ctx.Barrier(2), ctx.Queue()
        procs = [ctx.Process(target=_race, args=(run_dir, barrier, results)) for _ in range(2)]
        for p in procs:
            p.start()
        outcome = sorted(results.get(timeout=30) for _ in procs)
        for p in procs:
            p.join(timeout=30)
        assert outcome == ["busy", "won"], (trial, outcome)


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


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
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
        record = {n: (run_dir / ".hydra" / n).read_bytes()
                  for n in ("config.yaml", "overrides.yaml", "hydra.yaml")}
        second = run_cli("cascade_rl.train", [*base, "seed=7"], tmp_path)
        assert_one_error(second, str(run_dir), str(first.pid), "in use")
        assert first.poll() is None, "the refused run must not disturb the first"
        assert record == {n: (run_dir / ".hydra" / n).read_bytes() for n in record}, \
            "the refused run rewrote the live run's record"
        # kill it just after it logged the step of its last checkpoint (iteration k * every;
        # the next checkpoint is every - 1 iterations away): the log has a step past it
        wait_for(lambda: last_step() >= every and last_step() % every == 0, "a step to kill at")
    finally:
        first.send_signal(signal.SIGKILL)
        first.communicate()
    assert (run_dir / ".lock").read_text() == str(first.pid)  # the file outlives the kill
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
