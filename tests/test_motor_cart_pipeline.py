"""train, transfer, sweep and report with ``env=motor_cart``: the plant registry at work."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
import torch
from policy_helpers import compose_eval
from tensordict import TensorDict

from cascade_rl.config import ConfigError, SweepConfig
from cascade_rl.config.settings import compose_settings, to_settings
from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
from cascade_rl.evaluation.grid_rows import DIVERGED_REASON, grid_keys, pair_keys
from cascade_rl.evaluation.rollout import evaluation_initial_states
from cascade_rl.plants import get_plant
from cascade_rl.plants.motor_cart import MotorCartEnvConfig, MotorCartInnerLoopConfig
from cascade_rl.policy.file import DeterministicPolicy, load_eval_policy, load_policy, save_policy
from cascade_rl.policy.network import make_actor
from cascade_rl.reporting import report
from cascade_rl.safety import lipschitz_tv
from cascade_rl.sweep import run_from_config as sweep_main
from cascade_rl.training.building import actor_spec
from cascade_rl.training.run import run as train_run
from cascade_rl.transfer import run_from_config as transfer_main

CART = get_plant("motor_cart")
SMALL = ["env=motor_cart", "env.max_steps=30", "eval.num_initial_states=16"]
ENV = MotorCartEnvConfig(max_steps=30)


def cart_actor_spec() -> dict:
    """The cart's :func:`~cascade_rl.policy.network.make_actor` arguments (default config)."""
    return actor_spec(compose_settings("train", ["env=motor_cart"]))


def cart_gains(k_p, k_i) -> dict:
    return {"k_p": list(k_p), "k_i": list(k_i)}


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory) -> Path:
    """An untrained cart actor with seeded, perturbed weights (it does move the cart)."""
    spec = cart_actor_spec()
    with torch.random.fork_rng():
        torch.manual_seed(0)
        actor = make_actor(**spec)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.5 * torch.randn(p.shape, generator=g))
    path = tmp_path_factory.mktemp("cart_policy") / "policy.pt"
    save_policy(actor, path, spec=spec)
    return path


def test_train_one_iteration_on_the_cart(tmp_path):
    cfg = compose_settings("train", [
        "env=motor_cart", "env.num_envs=4", "env.max_steps=20", "algo.iterations=1",
        "algo.epochs=1", "algo.minibatch_size=40", "eval.num_initial_states=4", "eval.every=1",
        "logger=none", "progress=false"])
    assert cfg.env.plant == "motor_cart" and cfg.curriculum.anchor is None
    summary = train_run(cfg, tmp_path)
    assert summary["iterations"] == 1 and summary["frames"] == 4 * 20
    assert math.isfinite(summary["eval/return"]) and 0.0 <= summary["eval/p_fail"] <= 1.0
    policy = load_policy(tmp_path / "policy.pt")
    data = torch.load(tmp_path / "policy.pt", weights_only=True)
    assert data["spec"]["obs_dim"] == 2
    assert data["spec"]["action_low"] == [-2.0] and data["spec"]["action_high"] == [2.0]
    obs = evaluation_initial_states(CART, 5)
    action = policy(TensorDict({"observation": obs}, [5]))["action"]
    assert action.shape == (5, 1) and bool((action.abs() <= 2.0).all())


def test_curriculum_anchor_of_the_wrong_plant_is_a_config_error(tmp_path):
    # refused when the config is read (before any env is built)
    with pytest.raises(ConfigError, match=r"curriculum\.anchor=.*2 finite numbers"):
        compose_settings("train", ["env=motor_cart", "logger=none",
                                   "curriculum.anchor=[8.925,0.0,9.0,0.0]"])


@pytest.mark.slow
def test_transfer_at_the_default_cart_gains(tmp_path, policy_file, capsys):
    assert transfer_main(compose_eval("transfer", SMALL + [f"policy={policy_file}"]),
                         tmp_path) == 0
    doc = json.loads((tmp_path / "transfer.json").read_text())
    result, settings = doc["result"], doc["settings"]
    assert list(result) == list(pair_keys(CART))
    assert (result["k_p"], result["k_i"]) == (1.0, 8.0)
    assert settings["plant"] == "motor_cart" and settings["gain_names"] == ["k_p", "k_i"]
    assert settings["force_max"] == 2.0 and settings["command_max"] == 10.0
    assert result["tracking_error"] > 0 and result["D"] > 0 and result["alpha"] < 1
    assert result["bound_reason"] == "no transition noise (L = inf)"
    out = capsys.readouterr().out
    assert "transfer k_p=1 k_i=8:" in out and "true cost 1{x > 1}" in out


@pytest.mark.slow
def test_sweep_and_report_with_the_cart_gain_names(tmp_path, policy_file, capsys):
    cfg = compose_eval("sweep", SMALL + [f"policy={policy_file}", "grid.k_p=[0,2]",
                                         "grid.k_i=[1,8]", "report=true"])
    assert sweep_main(cfg, tmp_path) == 0
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["settings"]["k_p"] == [0.0, 2.0] and doc["settings"]["k_i"] == [1.0, 8.0]
    assert [list(r) for r in doc["grid"]] == [list(grid_keys(CART))] * 4
    assert [(r["k_p"], r["k_i"]) for r in doc["grid"]] == [(0, 1), (0, 8), (2, 1), (2, 8)]
    with open(tmp_path / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[:2] == ["k_p", "k_i"] and "control_saturated" in rows[0]
    for name in ("failure_heatmap.png", "tracking_error_heatmap.png", "certified_heatmap.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    assert "failure probability (rows k_i, columns k_p):" in capsys.readouterr().out
    # the library call gives the same rows, and batched equals pair by pair
    ics = evaluation_initial_states(CART, 16)
    joint = 1.0 - 0.05 / 4  # the sweep's default region: jointly over its 4 pairs (Bonferroni)
    assert doc["settings"]["pair_confidence_level"] == pytest.approx(joint)
    # the policy as the sweep ran it (its tanh kernel, settings.tanh: sigmoid by default)
    policy = load_eval_policy(policy_file, tanh=doc["settings"]["tanh"])
    lib = evaluate_gain_grid(policy, cart_gains([0.0, 2.0], [8.0, 1.0]), ics,
                             env=ENV, inner_loop=MotorCartInnerLoopConfig(),
                             certify_confidence=joint)
    for row, (kp, ki) in zip(lib, [(0.0, 8.0), (2.0, 1.0)]):
        (single,) = evaluate_gain_grid(policy, cart_gains([kp], [ki]), ics,
                                       env=ENV, inner_loop=MotorCartInnerLoopConfig(),
                                       certify_confidence=joint)
        assert row == single
        (swept,) = [r for r in doc["grid"] if (r["k_p"], r["k_i"]) == (kp, ki)]
        assert swept == {k: row[k] for k in grid_keys(CART)}


@pytest.mark.slow
def test_report_of_a_cart_multirun_matches_the_sweep(tmp_path, policy_file):
    """Two transfer jobs (one dir each, as a multirun writes them) aggregate to the sweep's rows."""
    for i, (kp, ki) in enumerate([(0.0, 1.0), (2.0, 1.0)]):
        job = compose_eval("transfer", SMALL + [f"policy={policy_file}", f"inner_loop.k_p={kp}",
                                                f"inner_loop.k_i={ki}"])
        assert transfer_main(job, tmp_path / "runs" / f"{i}_k_p={kp}_k_i={ki}") == 0
    sweep = compose_eval("sweep", SMALL + [f"policy={policy_file}", "grid.k_p=[0,2]",
                                           "grid.k_i=[1]"])
    assert sweep_main(sweep, tmp_path / "sweep") == 0
    table = report.collect(tmp_path / "runs")
    assert table.source == "multirun" and not table.warnings
    assert table.settings["plant"] == "motor_cart"
    assert table.gains == ("k_p", "k_i") and table.missing == []
    swept = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    for got, want in zip(table.rows, swept["grid"]):
        assert list(got) == list(want)
        for k in want:
            if isinstance(want[k], float):
                assert got[k] == pytest.approx(want[k], rel=1e-6, abs=1e-9), k
            else:
                assert got[k] == want[k], k


def test_saturated_and_diverging_cart_pairs():
    ics = evaluation_initial_states(CART, 16)
    pol = load_policy_from_actor()
    rows = evaluate_gain_grid(pol, cart_gains([1.0, 200.0], [8.0, 0.0]), ics, env=ENV,
                              inner_loop=MotorCartInnerLoopConfig(command_max=1e38))
    assert not rows[0]["diverged"] and rows[0]["alpha"] < 1
    bad = rows[1]
    assert bad["diverged"] and bad["failure_probability"] == 1.0
    assert bad["bound_reason"] == DIVERGED_REASON and bad["alpha"] is None
    assert bad["control_saturated"] is None  # not measured: the loop left the numbers
    # with the default 10 N limit the same loop saturates instead of diverging
    (sat,) = evaluate_gain_grid(pol, cart_gains([200.0], [0.0]), ics, env=ENV,
                                inner_loop=MotorCartInnerLoopConfig())
    assert not sat["diverged"] and sat["control_saturated"] and sat["alpha"] is None
    assert sat["bound_reason"].startswith("no contraction")


def load_policy_from_actor():
    return DeterministicPolicy(make_actor(**cart_actor_spec()))


def test_noise_gives_the_cart_a_finite_lipschitz_constant():
    env = MotorCartEnvConfig(max_steps=30, noise_std=0.2)
    (row,) = evaluate_gain_grid(load_policy_from_actor(), cart_gains([2.0], [16.0]),
                                evaluation_initial_states(CART, 16), env=env,
                                inner_loop=MotorCartInnerLoopConfig())
    assert row["L"] == pytest.approx(float(lipschitz_tv(0.2, 1.0, 0.05, 1.0)), rel=1e-6)
    assert row["L_P"] == pytest.approx(row["L"] * row["c_e"])
    assert row["bound_reason"] != "no transition noise (L = inf)"


def test_sweep_config_validates_the_cart_grid():
    for override, key in (("grid.k_p=[-1]", "grid.k_p"), ("grid.k_i=[]", "grid.k_i"),
                          ("grid.k_i=[2,2]", "grid.k_i")):
        with pytest.raises(ConfigError, match=f"invalid config value {key}="):
            to_settings(compose_eval("sweep", ["env=motor_cart", override]), SweepConfig)
    with pytest.raises(ConfigError, match=r"invalid config value env\.plant='boat'"):
        to_settings(compose_eval("sweep", ["env.plant=boat"]), SweepConfig)
