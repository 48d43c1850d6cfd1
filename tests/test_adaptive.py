"""The adaptive design end to end: ``sweep`` and ``certify`` with ``confidence.design=adaptive``
run real closed-loop rounds, stop the decided pairs, and say which statement holds.

The policy is a seeded untrained actor whose 60-step episodes fail about 5 % of the time at
``omega_n = 0.5`` and about 27 % at ``omega_n = 6``: at target 0.1 the latter are refuted at
the first look and only the others run the later rounds.
"""

from __future__ import annotations

import json

import pytest
import torch
from policy_helpers import compose_eval, save_test_policy

from cascade_rl.certify import run_from_config as certify_from_config
from cascade_rl.config import ConfigError, SweepConfig
from cascade_rl.config.settings import to_settings
from cascade_rl.evaluation.certification import certify_pairs
from cascade_rl.evaluation.jobs import grid_pairs
from cascade_rl.policy.file import load_eval_policy
from cascade_rl.safety.confidence import clopper_pearson_lower, clopper_pearson_upper
from cascade_rl.safety.sequential import plan_rounds
from cascade_rl.sweep import run_from_config

TARGET = 0.1
ADAPTIVE = ["env.max_steps=60", "eval.num_initial_states=16", "grid.omega_n=[0.5,6]",
            "grid.zeta=[0.1,0.5]", "confidence.design=adaptive", "confidence.rounds=3",
            "confidence.first_round=30", "confidence.final_share=0.5",
            f"confidence.target_failure={TARGET}"]


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    return save_test_policy(tmp_path_factory.mktemp("policy") / "policy.pt", seed=2)


def test_adaptive_sweep_runs_rounds_stops_decided_pairs_and_matches_the_library(
        tmp_path, policy_file, capsys):
    cfg = compose_eval("sweep", [f"policy={policy_file}", *ADAPTIVE])
    assert run_from_config(cfg, tmp_path) == 0
    out = capsys.readouterr().out
    doc = json.loads((tmp_path / "sweep.json").read_text())
    s, rows = doc["settings"], doc["grid"]
    plan = plan_rounds(TARGET, 0.95, 4, region="joint", rounds=3, first=30, final_share=0.5)
    assert s["design"] == "adaptive" and s["region"] == "joint" and s["num_pairs"] == 4
    cert = s["certificate"]
    assert cert["sizes"] == list(plan.sizes) and cert["alphas"] == pytest.approx(plan.alphas)
    assert sum(r["certificate_episodes"] for r in rows) == cert["episodes"]
    # the saving: a pair decided at the first look does not run the later rounds
    assert cert["rounds"][0]["pairs"] == 4 and 0 < cert["rounds"][-1]["pairs"] < 4
    assert any(r["refuted"] and r["certificate_episodes"] == plan.sizes[0] for r in rows)
    # each decision rests on the bound at the level of the look that made it
    for row, look in zip(rows, cert["decided_round"]):
        n = row["certificate_episodes"]
        assert n == plan.sizes[(look or plan.rounds) - 1]
        level = 1.0 - plan.alphas[(look or plan.rounds) - 1]
        k, nt = torch.tensor([row["failure_count"]]), torch.tensor([n])
        upper = float(clopper_pearson_upper(k, nt, level))
        lower = float(clopper_pearson_lower(k, nt, level))
        assert row["failure_upper"] == pytest.approx(upper, rel=1e-9)
        assert row["certified"] == (upper <= TARGET) and row["refuted"] == (lower > TARGET)
        assert (look == 0) == (not row["certified"] and not row["refuted"])
    # the same rounds as the library call (same seed: the same fresh initial conditions)
    settings = to_settings(cfg, SweepConfig)
    lib = certify_pairs(load_eval_policy(policy_file), grid_pairs(settings.grid), plan,
                        env=settings.env, inner_loop=settings.inner_loop,
                        seed=settings.eval.seed)
    for row, pair in zip(rows, lib["pairs"]):
        assert (row["failure_count"], row["certificate_episodes"]) == (
            pair["failure_count"], pair["episodes"])
        assert row["refuted"] == (pair["decision"] == "refuted")
    assert "round 1/3: 4 pairs x 30 episodes" in out
    assert ("jointly at 95% over the 4 pairs (Bonferroni: each pair's error 1.25% spent over "
            "3 looks") in out
    assert f"looks at {list(plan.sizes)} episodes per pair" in out


@pytest.mark.parametrize("region", ["joint", "per_pair"])
@pytest.mark.parametrize("design", ["fixed", "adaptive"])
def test_sweep_output_says_which_statement_holds(tmp_path, policy_file, capsys, region, design):
    cfg = compose_eval("sweep", [f"policy={policy_file}", "env.max_steps=20",
                                 "eval.num_initial_states=16", "grid.omega_n=[2,6]",
                                 "grid.zeta=[0.5]", f"confidence.region={region}",
                                 f"confidence.design={design}", "confidence.rounds=2",
                                 "confidence.first_round=8", "confidence.target_failure=0.3"])
    assert run_from_config(cfg, tmp_path) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines()
                if ln.startswith("certified region:"))
    s = json.loads((tmp_path / "sweep.json").read_text())["settings"]
    assert (s["region"], s["design"]) == (region, design)
    if region == "joint":
        assert s["correction"] == "Bonferroni"
        assert "jointly at 95% over the 2 pairs (Bonferroni" in line
    else:
        assert s["correction"] is None and "per pair at 95%" in line
        assert "does not hold jointly" in line
    if design == "adaptive":
        assert "adaptive design" in line and "spent over 2 looks" in line
    else:
        assert "fixed design, 16 episodes per pair" in line and "looks" not in line


def test_certify_adaptive_prints_and_writes_the_certificate(tmp_path, policy_file, capsys):
    cfg = compose_eval("certify", [f"policy={policy_file}", *ADAPTIVE[:2],
                                   "gains={omega_n: [0.5, 6], zeta: [0.5]}", *ADAPTIVE[4:]])
    assert certify_from_config(cfg, tmp_path) == 0
    out = capsys.readouterr().out
    doc = json.loads((tmp_path / "certify.json").read_text())
    plan = plan_rounds(TARGET, 0.95, 2, rounds=3, first=30, final_share=0.5)
    assert doc["settings"]["design"] == "adaptive"
    assert doc["settings"]["certificate"]["sizes"] == list(plan.sizes)
    assert all(p["certificate_episodes"] in plan.sizes for p in doc["pairs"])
    assert "round 1/3: 2 pairs x 30 episodes" in out
    assert "certified region:" in out and "adaptive design" in out


@pytest.mark.parametrize("workers", [1, 2])
def test_counts_do_not_depend_on_the_blocks_or_the_workers(policy_file, workers):
    """Blocks that cut across pairs (7 and 13 envs for 3 pairs x 10 episodes, the last one
    short) on one or two worker processes count the same failures, episode for episode, as
    one block of everything in this process."""
    from cascade_rl.evaluation.certification import round_blocks as blocks_of
    from cascade_rl.evaluation.certification import round_draws, run_block
    from cascade_rl.plants import get_plant
    from cascade_rl.plants.quadrotor import QuadrotorEnvConfig, QuadrotorInnerLoopConfig

    policy = load_eval_policy(policy_file)
    gains = {"omega_n": [0.5, 2.0, 6.0], "zeta": [0.5, 0.2, 0.5]}
    env, loop = QuadrotorEnvConfig(max_steps=60), QuadrotorInnerLoopConfig()
    plan = plan_rounds(TARGET, 0.95, 3, rounds=2, first=10, final_share=0.5)
    kw = {"env": env, "inner_loop": loop, "seed": 0}
    whole = certify_pairs(policy, gains, plan, block_envs=30, **kw)
    assert sum(p["failure_count"] for p in whole["pairs"]) > 0
    for block_envs in (7, 13):
        other = certify_pairs(policy, gains, plan, block_envs=block_envs, workers=workers, **kw)
        assert other["pairs"] == whole["pairs"] and other["episodes"] == whole["episodes"]
    # episode by episode: a block's flags are those of the same episodes run in one block
    draws = round_draws(get_plant("quadrotor"), 10, 0, 1)
    values = {k: torch.tensor(v) for k, v in gains.items()}
    def flags(block_envs):
        out = []
        for b in blocks_of(1, torch.arange(3), 10, block_envs, seed=0):
            out.append(run_block((policy, env, loop, {k: v[b.pairs] for k, v in values.items()},
                                  b, draws.take(b.episodes), "cpu", False, block_envs)))
        return torch.cat(out)
    assert torch.equal(flags(7), flags(30))


@pytest.mark.slow
def test_compiled_rounds_of_many_sizes_share_a_few_compiled_steps(policy_file):
    """Nine rounds of nine batch sizes with the compiled step: the blocks come in power-of-two
    sizes, so dynamo compiles a few steps, not one per round (one per round hit its recompile
    limit of 8 and failed the run), and the decisions are those of the eager step."""
    from cascade_rl.evaluation.certification import certify_pairs
    from cascade_rl.plants.quadrotor import QuadrotorEnvConfig, QuadrotorInnerLoopConfig

    torch._dynamo.reset()
    policy = load_eval_policy(policy_file)
    gains = {"omega_n": [0.5, 6.0], "zeta": [0.5, 0.5]}
    plan = plan_rounds(0.05, 0.95, 2, rounds=9, first=3, final_share=0.5)
    assert len(set(plan.sizes)) == 9
    kw = {"env": QuadrotorEnvConfig(max_steps=30), "inner_loop": QuadrotorInnerLoopConfig(),
          "block_envs": 256}
    compiled = certify_pairs(policy, gains, plan, compile=True, **kw)
    eager = certify_pairs(policy, gains, plan, **kw)
    def decisions(out):
        return [(p["decision"], p["failure_count"], p["episodes"]) for p in out["pairs"]]

    assert len(compiled["rounds"]) >= 5, compiled["rounds"]  # several sizes were compiled
    assert decisions(compiled) == decisions(eager)


@pytest.mark.parametrize("override, key", [
    ("confidence.design=sequential", "confidence.design"),
    ("confidence.region=family", "confidence.region"),
    ("confidence.rounds=0", "confidence.rounds"),
    ("confidence.first_round=0", "confidence.first_round"),
    ("confidence.final_share=0", "confidence.final_share"),
    ("confidence.final_share=1", "confidence.final_share"),  # the earlier looks need error
])
def test_bad_adaptive_settings_are_one_named_error(override, key):
    with pytest.raises(ConfigError, match=f"invalid config value {key}="):
        to_settings(compose_eval("sweep", [override]), SweepConfig)
    if override == "confidence.final_share=1":  # allowed with one look: the fixed design
        to_settings(compose_eval("sweep", [override, "confidence.rounds=1"]), SweepConfig)


def test_a_multirun_of_adaptive_jobs_keeps_the_per_pair_statement():
    """Each job of a multirun is a family of one; a fixed job's bound is recomputed at the
    joint level over the pairs found, an adaptive job's (its episodes depend on its data)
    cannot be, so the statement stays per pair."""
    from cascade_rl.safety.certificate_rows import joint_rows as _joint

    row = {"omega_n": 2.0, "zeta": 0.5, "failure_count": 0, "certificate_episodes": 300,
           "failure_upper": 0.00994, "certified": True, "refuted": False}
    base = {"region": "joint", "confidence_level": 0.95, "target_failure": 0.01,
            "correction": "Bonferroni"}
    fixed = dict(base, design="fixed")
    rows = _joint([row, {**row, "omega_n": 6.0}], fixed)
    # jointly over 2 pairs 0 failures need 368 episodes, per pair 299
    assert fixed["region"] == "joint" and not any(r["certified"] for r in rows)
    adaptive = dict(base, design="adaptive")
    assert _joint([row, {**row, "omega_n": 6.0}], adaptive)[0]["certified"]
    assert (adaptive["region"], adaptive["correction"]) == ("per_pair", None)
