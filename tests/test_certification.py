"""The certification pipeline: the fast path of the loaded policy, results that do
not depend on the workers, a resumed run that ends as an uninterrupted one (after an
interruption in process, and after a real SIGKILL of the CLI in the slow tier), a changed
plan refused, and a sharded sweep joined into the one-process sweep bit for bit (in process,
and as two Hydra joblib jobs in the slow tier)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from policy_helpers import compose_eval, save_test_policy

from cascade_rl import report as report_cmd
from cascade_rl.config import SweepConfig
from cascade_rl.config.settings import to_settings
from cascade_rl.evaluation import jobs
from cascade_rl.evaluation.certification import (
    RoundState,
    certification_cost,
    certify_pairs,
    make_plan,
)
from cascade_rl.evaluation.rollout import (
    episode_figures,
    evaluation_initial_states,
    failed_episodes,
    rollout_records,
)
from cascade_rl.evaluation.shards import merge_sweeps
from cascade_rl.plants import get_plant
from cascade_rl.plants.quadrotor import QuadrotorEnvConfig, QuadrotorInnerLoopConfig
from cascade_rl.policy.deterministic import deterministic_action
from cascade_rl.policy.file import load_eval_policy
from cascade_rl.sweep import run_from_config as sweep_main

ROOT = Path(__file__).resolve().parents[1]
#: 4 pairs, 40 steps, an adaptive plan of 3 looks (the policy fails 5-30 % of its episodes)
ADAPTIVE = ["env.max_steps=40", "eval.num_initial_states=16", "grid.omega_n=[0.5,2,6]",
            "grid.zeta=[0.1,0.5]", "confidence.design=adaptive", "confidence.rounds=3",
            "confidence.first_round=20", "confidence.final_share=0.5",
            "confidence.target_failure=0.1", "block_envs=50"]


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    return save_test_policy(tmp_path_factory.mktemp("policy") / "policy.pt", seed=2)


def _sweep(tmp_path: Path, name: str, overrides: list[str]) -> dict:
    out = tmp_path / name
    assert sweep_main(compose_eval("sweep", overrides), out) == 0
    return json.loads((out / "sweep.json").read_text())


def _same(a: dict, b: dict) -> None:
    """Two sweep documents equal but for the wall times and the worker count."""
    def strip(doc):
        doc = json.loads(json.dumps(doc))
        s = doc["settings"]
        for k in ("wall_time_s", "workers", "shards"):
            s.pop(k, None)
        cert = s.get("certificate")
        if cert:
            cert.pop("wall_time_s")
            cert.pop("resumed_rounds")
            for r in cert["rounds"]:
                r.pop("wall_time_s")
        return doc
    assert strip(a) == strip(b)


@pytest.mark.parametrize("tanh", ["torch", "sigmoid"])
def test_the_loaded_policy_stays_on_the_fast_path(policy_file, tanh):
    """``load_eval_policy`` switches the log-prob off; the rollouts still run the policy on
    tensors (its module is never called), with the module's actions bit for bit (under
    either tanh kernel)."""
    policy = load_eval_policy(policy_file, tanh=tanh)
    assert deterministic_action(policy) is not None
    calls = []
    policy.register_forward_pre_hook(lambda *a: calls.append(1))
    plant = get_plant("quadrotor")
    ics = evaluation_initial_states(plant, 12)
    env = plant.closed_loop_env(QuadrotorEnvConfig(max_steps=30),
                                     QuadrotorInnerLoopConfig(), (12,),
                                     {"omega_n": torch.full((12,), 2.0),
                                      "zeta": torch.full((12,), 0.5)}, seed=0)
    records = rollout_records(env, policy, ics, plant=plant, steps=30)
    failed = failed_episodes(env, policy, ics, steps=30)
    assert calls == []
    assert torch.equal(failed, episode_figures(records, plant)["failed"])
    from tensordict import TensorDict
    obs = torch.randn(5, 4)
    with torch.inference_mode():
        module = policy(TensorDict({"observation": obs}, [5]))["action"]
        assert torch.equal(deterministic_action(policy)(obs), module)
    # a policy the fast path cannot run is refused, not run slowly
    from tensordict.nn import TensorDictModule
    other = TensorDictModule(torch.nn.Linear(4, 2), ["observation"], ["action"])
    with pytest.raises(ValueError, match="make_actor policy"):
        failed_episodes(env, other, ics, steps=30)


def test_sweep_results_do_not_depend_on_the_workers(tmp_path, policy_file):
    for design in ("fixed", "adaptive"):
        over = [f"policy={policy_file}", *ADAPTIVE, f"confidence.design={design}"]
        one = _sweep(tmp_path, f"{design}1", [*over, "workers=1"])
        two = _sweep(tmp_path, f"{design}2", [*over, "workers=2"])
        assert two["settings"]["workers"] == 2
        _same(one, two)


def test_a_resumed_certification_ends_as_an_uninterrupted_one(tmp_path, policy_file):
    policy = load_eval_policy(policy_file)
    cfg = to_settings(compose_eval("sweep", [f"policy={policy_file}", *ADAPTIVE]), SweepConfig)
    gains = jobs.grid_pairs(cfg.grid)
    plan = make_plan(cfg.confidence, 6, 16)
    kw = {"env": cfg.env, "inner_loop": cfg.inner_loop, "seed": 3, "block_envs": 50}
    whole = certify_pairs(policy, gains, plan, **kw)
    assert len(whole["rounds"]) >= 2

    class Killed(Exception):
        pass

    def kill_after_first(line):
        raise Killed(line)

    key = jobs.plan_key(cfg, gains)
    state = RoundState(tmp_path / "state.json", key, resume=True)
    with pytest.raises(Killed):
        certify_pairs(policy, gains, plan, state=state, log=kill_after_first, **kw)
    assert json.loads((tmp_path / "state.json").read_text())["look"] == 1
    resumed = certify_pairs(policy, gains, plan, state=state, **kw)
    assert resumed["resumed_rounds"] == 1
    assert resumed["pairs"] == whole["pairs"] and resumed["episodes"] == whole["episodes"]
    assert [r["pairs"] for r in resumed["rounds"]] == [r["pairs"] for r in whole["rounds"]]
    # another plan is refused in one line naming what changed
    other = RoundState(tmp_path / "state.json", {**key, "target_failure": 0.05})
    with pytest.raises(ValueError, match=r"^cannot resume from .*target_failure=0.1, this run "
                                         r"target_failure=0.05 \(delete it"):
        other.load()


@pytest.mark.parametrize("change", ["confidence.target_failure=0.05", "confidence.level=0.9",
                                    "grid.zeta=[0.1,0.6]", "confidence.rounds=4",
                                    "eval.seed=7", "policy"])
def test_a_resume_with_another_plan_is_refused_before_any_work(tmp_path, policy_file, capsys,
                                                                change):
    over = [f"policy={policy_file}", *ADAPTIVE]
    assert sweep_main(compose_eval("sweep", over), tmp_path) == 0
    (tmp_path / "sweep.json").unlink()
    if change == "policy":
        change = f"policy={save_test_policy(tmp_path / 'other.pt', seed=5)}"
    capsys.readouterr()
    assert sweep_main(compose_eval("sweep", [*over, change, "resume=true"]), tmp_path) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: cannot resume from ")
    assert not (tmp_path / "sweep.json").exists()


def test_a_sharded_sweep_joins_into_the_one_process_sweep(tmp_path, policy_file, capsys):
    for design in ("fixed", "adaptive"):
        over = [f"policy={policy_file}", *ADAPTIVE, f"confidence.design={design}"]
        one = _sweep(tmp_path, f"one_{design}", over)
        root = tmp_path / f"multirun_{design}"
        for i in (0, 1):
            shard = _sweep(root, str(i), [*over, f"shard.index={i}", "shard.count=2"])
            assert shard["settings"]["shard"]["index"] == i
            assert shard["settings"]["family_size"] == 6  # each pair spends a / 6
        assert report_cmd.main([str(root)]) == 0
        merged = json.loads((root / "sweep.json").read_text())
        _same(merged, one)
        assert "joined the shards" in capsys.readouterr().out
    # a missing shard is refused in one line
    (root / "sweep.json").unlink()
    (root / "1" / "sweep.json").unlink()
    with pytest.raises(ValueError, match="not indices 0..1 of 2"):
        merge_sweeps(root)


def test_the_cost_is_known_before_the_run(policy_file):
    cfg = to_settings(compose_eval("sweep", [f"policy={policy_file}", *ADAPTIVE]), SweepConfig)
    cost = certification_cost(cfg)
    plan = make_plan(cfg.confidence, 6, 16)
    assert cost["certificate_episodes"] == 6 * plan.max_episodes
    assert cost["figure_episodes"] == 6 * 16 + 16
    assert cost["env_steps"] == cost["episodes"] * 40


@pytest.mark.slow
def test_a_sigkilled_sweep_resumes_at_its_last_finished_round(tmp_path, policy_file):
    """The sweep CLI SIGKILLed after its first finished round (the state file says so), then
    run again with ``resume=true`` in the same run dir: the same decisions, counts and bounds
    as an uninterrupted run."""
    over = [f"policy={policy_file}", "env.max_steps=200", "eval.num_initial_states=16",
            "grid.omega_n=[0.5,2,6]", "grid.zeta=[0.1,0.5]", "confidence.design=adaptive",
            "confidence.rounds=3", "confidence.first_round=200", "confidence.final_share=0.5",
            "confidence.target_failure=0.01", "workers=1", "block_envs=2048"]
    whole = _sweep(tmp_path, "whole", over)
    run_dir = tmp_path / "killed"
    cmd = [sys.executable, "-m", "cascade_rl.sweep", *over, f"hydra.run.dir={run_dir}"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    state = run_dir / jobs.STATE_FILE
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if state.exists() and json.loads(state.read_text())["look"] >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (run_dir / "sweep.json").exists()
    done = subprocess.run([*cmd, "resume=true"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "resumed" in done.stdout
    resumed = json.loads((run_dir / "sweep.json").read_text())
    assert resumed["settings"]["certificate"]["resumed_rounds"] >= 1
    _same(resumed, whole)


@pytest.mark.slow
def test_two_joblib_jobs_give_the_one_process_sweep(tmp_path, policy_file):
    over = [f"policy={policy_file}", *ADAPTIVE]
    one = _sweep(tmp_path, "one", over)
    root = tmp_path / "multirun"
    run = subprocess.run(
        [sys.executable, "-m", "cascade_rl.sweep", "-m", *over, "shard.count=2",
         "shard.index=0,1", "hydra/launcher=joblib", f"hydra.sweep.dir={root}"],
        cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
        text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert report_cmd.main([str(root)]) == 0
    _same(json.loads((root / "sweep.json").read_text()), one)


@pytest.mark.parametrize("tanh", ["torch", "sigmoid"])
def test_the_benchmarks_plain_rollout_is_the_certification_path(policy_file, tanh):
    """benchmarks/certification_throughput.py's plain closed loop and MLP fail the same
    episodes as the library's block (so its ratio compares the same work), under each tanh
    kernel; the plain MLP gives the library's actions."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "certification_throughput", ROOT / "benchmarks" / "certification_throughput.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    cfg = to_settings(compose_eval("sweep", [f"policy={policy_file}", "env.max_steps=60"]),
                      SweepConfig)
    policy = load_eval_policy(policy_file, tanh=tanh)
    w, c = bench.plain_weights(policy, tanh), bench.plain_constants(cfg.env, cfg.inner_loop)
    block = bench.make_blocks(256, 1)[0]
    lib = bench.run_block(bench.library_task(policy, cfg, block))
    plain = bench.plain_failures(w, c, *block[:3], 60)
    assert 0 < int(lib.sum()) < 256 and torch.equal(lib, plain)
