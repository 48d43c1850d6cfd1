import io
import math
import subprocess
import sys

import pytest
import torch
from policy_helpers import small_train_cfg
from tensordict import TensorDict

from cascade_rl.config import TrainConfig
from cascade_rl.policy.file import load_policy
from cascade_rl.training.progress import Progress
from cascade_rl.training.run import run
from cascade_rl.training.trainer import PPOLagrangianTrainer, discounted_cost_estimate


def small_cfg(**over) -> TrainConfig:
    return small_train_cfg(**over)


def test_discounted_cost_estimate_formula():
    cost = torch.tensor([[0.0, 1.0, 1.0], [1.0, 0.0, 0.0]])
    g = 0.9
    expected = ((0.9 + 0.81) + 1.0) / 2 / 3
    assert math.isclose(discounted_cost_estimate(cost, g).item(), expected, rel_tol=1e-6)


def test_two_iterations_finite_losses_and_checkpoint(tmp_path, capsys):
    summary = run(small_cfg(progress=True), tmp_path)
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("train: ")]
    # stdout is not a terminal here: a progress line per tenth of the run (each of 2 iterations)
    assert [ln.split(" (")[0] for ln in lines] == ["train: iteration 1/2", "train: iteration 2/2"]
    assert "p_fail=" in lines[-1] and "lam=" in lines[0]
    assert summary["iterations"] == 2 and summary["frames"] == 2 * 4 * 20
    assert (tmp_path / "checkpoint.pt").is_file() and (tmp_path / "policy.pt").is_file()
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    for h in state["history"]:
        for k in ("train/loss_objective", "train/loss_critic"):
            assert math.isfinite(h[k])


def test_two_identical_runs_write_the_same_policy_bytes(tmp_path):
    """The policy file holds no wall-clock figure (the last evaluation's ``time/*`` are left
    out), so a rerun of the same config and seed writes the same bytes: one policy_sha256."""
    cfg = small_cfg(**{"eval.every": 1})
    run(cfg, tmp_path / "a")
    run(cfg, tmp_path / "b")
    a, b = ((tmp_path / d / "policy.pt").read_bytes() for d in "ab")
    meta = torch.load(tmp_path / "a" / "policy.pt", weights_only=True)["meta"]
    assert meta["last_eval"] and not any(k.startswith("time/") for k in meta["last_eval"])
    assert a == b


def test_a_run_that_ends_trained_before_the_curriculum_releases_says_when(tmp_path):
    """A criterion any policy meets (failure <= 0.999, any final distance) with the curriculum
    still pulling at the end (60 iterations of decay, 2 run): the last evaluation says trained,
    and so does ``trained_at`` (it was null). Early stopping still waits for the release."""
    loose = {"lagrangian.delta": 0.999, "eval.goal_distance": 1e9, "eval.min_in_goal": 0.0}
    summary = run(small_cfg(**loose), tmp_path / "a")
    assert summary["eval/trained"] == 1.0 and summary["trained_at"] == 2
    # released at iteration 1: early stopping at the first trained iterate, as before
    summary = run(small_cfg(**loose, **{"curriculum.decay_iterations": 1, "algo.iterations": 3}),
                  tmp_path / "b")
    assert summary["trained_at"] == 1 and summary["iterations"] == 1


def test_the_main_job_prints_training_progress_off_a_terminal(tmp_path, capsys):
    """``make run > log``: the main job's training prints its progress lines too (then the
    sweep's summary), so a log or CI shows the run moving."""
    from cascade_rl.main import main

    main(["--results", str(tmp_path / "r"), "algo.iterations=2", "env.num_envs=4",
          "env.max_steps=20", "eval.num_initial_states=4", "logger=none",
          "--sweep", "grid.omega_n=[2,6]", "--sweep", "grid.zeta=[0.5]",
          "--sweep", "eval.num_initial_states=8", "--sweep", "env.max_steps=20"])
    out = capsys.readouterr().out.splitlines()
    lines = [ln.split(" (")[0] for ln in out if ln.startswith("train: iteration")]
    assert lines == ["train: iteration 1/2", "train: iteration 2/2"], out[:20]
    assert any(ln.strip().startswith("certified region: ") for ln in out), out


@pytest.mark.parametrize("anchor, direction", [([9.5, 0.0, 9.0, 0.0], 1),
                                               ([2.0, 0.0, 5.0, 0.0], -1)])
def test_lambda_moves_with_violations(anchor, direction, tmp_path):
    """Episodes forced to start outside the safe set raise lambda; safe ones lower it."""
    cfg = small_cfg(**{"curriculum.anchor": anchor, "curriculum.start_weight": 1.0,
                       "curriculum.decay_iterations": 100, "lagrangian": "dual_ascent"})
    trainer = PPOLagrangianTrainer(cfg, tmp_path)
    lam0 = trainer.multiplier.lambda_.item()
    m = trainer.step()
    lam1 = trainer.multiplier.lambda_.item()
    c = m["train/discounted_cost"]
    assert (c > cfg.lagrangian.delta) == (direction > 0)
    eta = 0.02  # the paper's dual ascent (conf/lagrangian/dual_ascent.yaml: symmetric, no lr_up)
    assert cfg.lagrangian.lr == eta and cfg.lagrangian.lr_up is None
    assert math.isclose(lam1, max(0.0, lam0 + eta * (c - 0.025)), rel_tol=1e-5)
    assert (lam1 - lam0) * direction > 0
    trainer.shutdown()


def test_resume_gives_same_next_update(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    cfg = small_cfg(**{"algo.iterations": 3})
    full = PPOLagrangianTrainer(cfg, a)
    for _ in range(2):
        full.step()
    full.save_checkpoint()
    m_full = full.step()
    full.shutdown()

    resumed = PPOLagrangianTrainer(cfg, b)
    resumed.resume(a / "checkpoint.pt")
    assert resumed.iteration == 2
    m_res = resumed.step()
    resumed.shutdown()
    assert m_res["iteration"] == 2
    for key in ("train/episode_return", "train/loss_objective", "train/lambda"):
        assert m_res[key] == m_full[key], key
    for p, q in zip(full.actor.parameters(), resumed.actor.parameters()):
        assert torch.equal(p, q)


def test_cost_critic_mode_runs(tmp_path):
    summary = run(small_cfg(**{"algo.loss_mode": "cost_critic", "algo.iterations": 1}), tmp_path)
    assert summary["iterations"] == 1


def test_load_policy_is_deterministic_module(tmp_path):
    run(small_cfg(**{"algo.iterations": 1}), tmp_path)
    policy = load_policy(tmp_path / "policy.pt")
    td = TensorDict({"observation": torch.rand(5, 4) * 8}, [5])
    a1, a2 = policy(td.clone())["action"], policy(td.clone())["action"]
    assert a1.shape == (5, 2) and torch.equal(a1, a2)
    assert (a1[:, 1].abs() <= 0.1).all()  # the gentle policy's own pitch bound


def test_missing_and_corrupt_policy(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_policy(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="cannot read"):
        load_policy(bad)


def test_resume_without_checkpoint_fails_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        run(small_cfg(resume=True), tmp_path)


@pytest.mark.slow
def test_cli_rejects_invalid_value_before_work(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "cascade_rl.train", "algo.lr=-1", f"hydra.run.dir={tmp_path}"],
        capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 2
    assert "algo.lr=-1" in out.stderr and "allowed" in out.stderr
    assert not (tmp_path / "checkpoint.pt").exists()


@pytest.mark.slow
def test_cli_two_iterations(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "cascade_rl.train", "algo.iterations=1", "env.num_envs=4",
         "env.max_steps=10", "algo.minibatch_size=20", "eval.num_initial_states=4",
         "logger=none", "progress=false", f"hydra.run.dir={tmp_path}"],
        capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "policy.pt").is_file() and "train summary" in out.stdout


@pytest.mark.slow
def test_sigkill_then_resume_finishes_with_clean_history(tmp_path):
    import json
    import os
    import signal
    import time

    n_iter = 40
    args = [sys.executable, "-m", "cascade_rl.train", f"algo.iterations={n_iter}",
            "env.num_envs=8", "env.max_steps=20", "algo.minibatch_size=80", "algo.epochs=1",
            "eval.num_initial_states=4", "checkpoint_every=1", "logger=none", "progress=false",
            f"hydra.run.dir={tmp_path}"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = tmp_path / "checkpoint.pt"
    deadline = time.time() + 120
    while not ckpt.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    state = torch.load(ckpt, weights_only=True)  # never half-written: loads
    assert 1 <= state["iteration"] < n_iter
    out = subprocess.run(args + ["resume=true"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    history = json.loads((tmp_path / "metrics.json").read_text())
    assert [h["iteration"] for h in history] == list(range(n_iter))
    assert not list(tmp_path.glob(".checkpoint.pt.*"))  # no temporary file left behind


@pytest.mark.slow
def test_same_seed_same_metrics_different_seed_differs(tmp_path):
    def history(seed, sub):
        trainer = PPOLagrangianTrainer(small_cfg(seed=seed), tmp_path / sub)
        out = [trainer.step() for _ in range(2)]
        trainer.shutdown()
        return [{k: v for k, v in h.items() if not k.startswith("time/")} for h in out]

    a, b, c = history(0, "a"), history(0, "b"), history(1, "c")
    assert a == b
    assert a != c


@pytest.mark.slow
def test_exploration_schedule_caps_the_log_std(tmp_path):
    # ceiling -0.5 at iterations 0-1, then -1.0 at 2 and -1.5 from 3 on; without a schedule the
    # learnt log-std stays near its initial -0.5 over four iterations
    cfg = small_train_cfg(**{"algo.iterations": 5, "exploration.final_log_std": -1.5,
                             "exploration.start": 1, "exploration.end": 3})
    trainer = PPOLagrangianTrainer(cfg, tmp_path)
    stds = [trainer.step()["train/policy_log_std"] for _ in range(5)]
    assert stds[0] > -0.6 and stds[1] <= -0.5 + 1e-6
    assert stds[2] == pytest.approx(-1.0) and stds[3] == pytest.approx(-1.5)
    assert stds[4] <= -1.5 + 1e-6
    policy = trainer.actor.module[0].module[-1].log_std.detach()
    assert bool((policy <= -1.5 + 1e-6).all())  # the policy's own parameter, what is saved
    free = PPOLagrangianTrainer(small_train_cfg(**{"algo.iterations": 5}), tmp_path / "free")
    assert [free.step()["train/policy_log_std"] for _ in range(5)][-1] > -0.7


def test_exploration_schedule_is_validated():
    from cascade_rl.config import ConfigError

    with pytest.raises(ConfigError, match="exploration.final_log_std=0.0.*<= actor.init_log_std"):
        small_train_cfg(**{"exploration.final_log_std": 0.0})
    with pytest.raises(ConfigError, match="exploration.end=3"):
        small_train_cfg(**{"exploration.start": 5, "exploration.end": 3})


class _Terminal(io.StringIO):
    """A text stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize("total, expected", [(50, list(range(5, 51, 5))), (3, [1, 2, 3]),
                                             (25, [3, 6, 9, 12, 15, 18, 21, 24, 25])])
def test_progress_prints_a_line_per_tenth_when_not_a_terminal(total, expected):
    out = io.StringIO()
    bar = Progress(total, stream=out)
    for k in range(1, total + 1):
        bar.update(k, {"ret": "-1.0"})
    bar.close()
    lines = out.getvalue().splitlines()
    assert [int(ln.split()[2].split("/")[0]) for ln in lines] == expected
    assert all(ln.startswith("train: iteration ") and "ret=-1.0" in ln for ln in lines)


def test_progress_resumed_and_disabled():
    out = io.StringIO()
    bar = Progress(20, 14, stream=out)  # a resumed run: the lines it still reaches
    for k in range(15, 21):
        bar.update(k, {})
    assert [ln.split(" (")[0] for ln in out.getvalue().splitlines()] == [
        "train: iteration 16/20", "train: iteration 18/20", "train: iteration 20/20"]
    quiet = io.StringIO()
    off = Progress(20, stream=quiet, enabled=False)
    for k in range(1, 21):
        off.update(k, {"ret": "0"})
    assert quiet.getvalue() == ""


def test_progress_is_a_tqdm_bar_on_a_terminal():
    out = _Terminal()
    bar = Progress(30, stream=out)
    for k in range(1, 31):
        bar.update(k, {"ret": "-2.5"})
    bar.close()
    text = out.getvalue()
    assert bar.bar is not None and "30/30" in text and "ret=-2.5" in text and "\r" in text
    assert "train: iteration" not in text
