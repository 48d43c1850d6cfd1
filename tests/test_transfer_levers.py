"""Training-only task shaping: look-ahead cost, goal shaping, the in-goal criterion, and the
multiplier's relative step (the levers of docs/transfer.md)."""

import pytest
import torch
from policy_helpers import small_train_cfg
from tensordict import TensorDict
from torchrl.envs import Compose, ObservationNorm, ParallelEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from cascade_rl.config import ConfigError
from cascade_rl.evaluation.rollout import episode_figures, rollout_records
from cascade_rl.objectives import LagrangeMultiplier
from cascade_rl.plants import get_plant
from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv
from cascade_rl.training.building import multiplier_kwargs
from cascade_rl.training.trainer import PPOLagrangianTrainer
from cascade_rl.transforms import CostSum, GoalShaping, LookaheadCost

MARGIN, TAU = 0.05, 0.8


def shaped(batch=16, seed=0, *extra):
    base = ReducedQuadrotorEnv(batch_size=[batch], seed=seed, cost_margin=MARGIN)
    return TransformedEnv(base, Compose(LookaheadCost(0, 1, 9.0, horizon=TAU, margin=MARGIN),
                                        GoalShaping([0, 2], [8.925, 9.0], coeff=0.3),
                                        *extra))


def near_wall(batch=16, seed=0):
    """States close to the wall with velocities both ways, so both costs fire."""
    g = torch.Generator().manual_seed(seed)
    s = torch.rand(batch, 4, generator=g)
    return torch.stack([8.4 + 0.6 * s[:, 0], 2 * s[:, 1] - 1, 8.0 + 2 * s[:, 2],
                        2 * s[:, 3] - 1], -1)


@pytest.mark.slow
def test_specs_and_parallel_env():
    check_env_specs(shaped())
    penv = ParallelEnv(2, lambda: shaped(batch=3))
    try:
        check_env_specs(penv)
    finally:
        penv.close()


def test_costs_and_rewards_follow_their_formulas():
    env = shaped()
    plain = ReducedQuadrotorEnv(batch_size=[16], seed=0, cost_margin=MARGIN)
    s0 = near_wall()
    td, ref = (e.reset(TensorDict({"outer_state": s0}, [16])) for e in (env, plain))
    fired = 0
    for t in range(30):
        a = torch.tensor([[0.0, 0.3 * (-1) ** (t // 10)]]).expand(16, 2)
        out, out_ref = env.step(td.set("action", a)), plain.step(ref.set("action", a))
        nxt, nxt_ref = out["next"], out_ref["next"]
        s = nxt["outer_state"]
        assert torch.equal(s, nxt_ref["outer_state"])  # shaping never touches the physics
        ahead = (s[:, :1] + TAU * s[:, 1:2] > 9.0 - MARGIN).float()
        assert torch.equal(nxt["cost"], torch.maximum(nxt_ref["cost"], ahead))
        dist = torch.hypot(s[:, :1] - 8.925, s[:, 2:3] - 9.0)
        torch.testing.assert_close(nxt["reward"], nxt_ref["reward"] - 0.3 * dist)
        fired += int((ahead > nxt_ref["cost"]).sum())
        td, ref = nxt, nxt_ref
    assert fired > 0  # the look-ahead did add cost where the plain cost was 0


def test_observation_transform_changes_neither_cost_nor_reward():
    a = shaped()
    b = shaped(16, 0, ObservationNorm(loc=100.0, scale=0.01, in_keys=["observation"]))
    s0 = near_wall()
    ta, tb = (e.reset(TensorDict({"outer_state": s0}, [16])) for e in (a, b))
    for _ in range(10):
        act = torch.tensor([[1.0, 0.2]]).expand(16, 2)
        na, nb = a.step(ta.set("action", act))["next"], b.step(tb.set("action", act))["next"]
        for key in ("cost", "reward", "outer_state"):
            assert torch.equal(na[key], nb[key]), key
        assert not torch.equal(na["observation"], nb["observation"])
        ta, tb = na, nb


@pytest.mark.parametrize("make, match", [
    (lambda: LookaheadCost(0, 1, 9.0, horizon=-1.0), "horizon"),
    (lambda: LookaheadCost(0, 1, float("nan")), "x_max"),
    (lambda: LookaheadCost(0, 1, 9.0, margin=-0.1), "margin"),
    (lambda: GoalShaping([0, 2], [8.9], coeff=1.0), "one value per position"),
    (lambda: GoalShaping([0, 2], [8.9, float("inf")]), "target"),
    (lambda: GoalShaping([0, 2], [8.9, 9.0], coeff=-1.0), "coeff"),
])
def test_bad_arguments_are_named(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_trainer_builds_the_shaping_from_the_config(tmp_path):
    t = PPOLagrangianTrainer(small_train_cfg(**{"shaping.lookahead": 0.5,
                                                "shaping.goal_coeff": 0.2}), tmp_path)
    kinds = [type(x) for x in t.env.transform]
    assert GoalShaping in kinds and LookaheadCost in kinds and kinds[-1] is CostSum
    look = next(x for x in t.env.transform if isinstance(x, LookaheadCost))
    assert (look.horizon, look.margin) == (0.5, t.env.base_env.cost_margin)
    goal = next(x for x in t.env.transform if isinstance(x, GoalShaping))
    assert goal.target.tolist() == pytest.approx([8.925, 9.0])  # the anchor's position
    # the evaluation env is the plain task
    assert not isinstance(t.eval_env, TransformedEnv)
    plain = PPOLagrangianTrainer(small_train_cfg(shaping="none"), tmp_path / "plain")
    assert [type(x) for x in plain.env.transform][1:] == [CostSum]


@pytest.mark.parametrize("key, value, match", [
    ("shaping.lookahead", -1, "shaping.lookahead"),
    ("shaping.goal_coeff", -0.5, "shaping.goal_coeff"),
    ("eval.min_in_goal", 1.5, "eval.min_in_goal"),
    ("eval.goal_radius", 0, "eval.goal_radius"),
])
def test_bad_config_values_are_named(key, value, match):
    with pytest.raises(ConfigError, match=match):
        small_train_cfg(**{key: value})


def test_goal_target_of_the_wrong_length_is_named(tmp_path):
    with pytest.raises(ConfigError, match="shaping.goal_target"):
        PPOLagrangianTrainer(small_train_cfg(**{"shaping.goal_coeff": 0.1,
                                                "shaping.goal_target": [8.9]}), tmp_path)


@pytest.mark.parametrize("min_in_goal", [0.0, 1.0])
def test_in_goal_fraction_is_part_of_trained(min_in_goal, tmp_path):
    cfg = small_train_cfg(**{"eval.min_in_goal": min_in_goal, "eval.goal_distance": 100.0,
                             "eval.num_initial_states": 8})
    t = PPOLagrangianTrainer(cfg, tmp_path)
    m = t.evaluate()
    plant = get_plant("quadrotor")
    fig = episode_figures(rollout_records(t.eval_env, t.actor, t.eval_states, plant=plant),
                          plant)
    assert m["eval/in_goal"] == (fig["final_distance"] < 0.1).float().mean().item()
    assert m["eval/in_goal"] < 1.0  # an untrained policy does not end in the ball everywhere
    want = fig["failed"].float().mean().item() <= 0.025 and m["eval/in_goal"] >= min_in_goal
    assert m["eval/trained"] == float(want)


def test_relative_multiplier_step():
    lag = LagrangeMultiplier(delta=[0.025, 0.08], lambda_0=[1.0, 0.0], lr=[0.02, 0.5],
                             normalize=[False, True])
    lam = lag.update(torch.tensor([0.125, 0.12]))
    torch.testing.assert_close(lam, torch.tensor([1.0 + 0.02 * 0.1, 0.5 * 0.04 / 0.08]))
    # the default is the plain step, bit for bit
    a, b = LagrangeMultiplier(lr=0.3), LagrangeMultiplier(lr=0.3, normalize=False)
    for c in (0.1, 0.0, 0.7):
        assert torch.equal(a.update(c), b.update(c))
    with pytest.raises(ValueError, match="normalize"):
        LagrangeMultiplier(delta=[0.1, 0.2], normalize=[True])
    # err_scale is not saved: an older state dict loads
    state = {k: v for k, v in lag.state_dict().items()}
    assert "err_scale" not in state
    LagrangeMultiplier(delta=[0.025, 0.08], normalize=[False, True]).load_state_dict(state)


def test_reference_constraint_steps_on_the_relative_error(tmp_path):
    cfg = small_train_cfg(constraint="reference_variation")
    assert multiplier_kwargs(cfg)["normalize"] == [False, True]  # conf/constraint/*.yaml
    lag = PPOLagrangianTrainer(cfg, tmp_path).multiplier
    assert lag.err_scale.tolist() == pytest.approx([1.0, cfg.constraint.d_max])
    before = lag.lambda_[1].item()
    lam = lag.update(torch.tensor([0.0, 2 * cfg.constraint.d_max]))  # D twice its bound
    assert lam[1].item() == pytest.approx(before + cfg.constraint.lr_up * 1.0)


def test_asymmetric_output_bound_keeps_the_initial_policy_at_hover():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from cascade_rl.training.building import actor_spec

    cfg = small_train_cfg(**{"actor.output_bound": [5.0, 0.1], "actor.output_low": [5.0, 0.3]})
    spec = actor_spec(cfg)
    assert spec["action_low"] == pytest.approx([-5.0, -0.3])
    assert spec["action_high"] == pytest.approx([5.0, 0.1])
    from cascade_rl.policy.network import make_actor

    actor = make_actor(**spec)
    obs = get_plant("quadrotor").physics.sample_outer((64,), torch.Generator().manual_seed(0))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        act = actor(TensorDict({"observation": obs}, [64]))["action"]
    assert act[:, 1].abs().max() < 0.01  # near level pitch, not the box's centre (-0.1)
    with torch.no_grad():
        sampled = torch.stack([actor(TensorDict({"observation": obs}, [64]))["action"]
                               for _ in range(20)])
    assert sampled[..., 1].min() >= -0.3 and sampled[..., 1].max() <= 0.1


@pytest.mark.parametrize("over", [{"actor.output_low": [5.0, 0.3]},  # no output_bound
                                  {"actor.output_bound": [5.0, 0.1], "actor.output_low": [0.3]},
                                  {"actor.output_bound": [5.0, 0.1],
                                   "actor.output_low": [5.0, -0.3]}])
def test_bad_output_low_is_named(over):
    with pytest.raises(ConfigError, match="actor.output_low"):
        small_train_cfg(**{"actor": "full_range", **over})
