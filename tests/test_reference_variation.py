"""Reference-variation control: a second constraint with its own multiplier, and a penalty."""

from __future__ import annotations

import math

import pytest
import torch
from policy_helpers import small_train_cfg
from tensordict import TensorDict

from cascade_rl.config import ConfigError, TrainConfig
from cascade_rl.config.settings import compose, compose_settings, to_settings
from cascade_rl.objectives import LagrangeMultiplier, PPOLagrangianLoss
from cascade_rl.policy.network import make_actor, make_critic
from cascade_rl.training.building import multiplier_kwargs
from cascade_rl.training.reference_constraint import reference_increments
from cascade_rl.training.trainer import PPOLagrangianTrainer


def small_cfg(**over) -> TrainConfig:
    return small_train_cfg(**{"algo.epochs": 1, **over})


def test_vector_multiplier_updates_each_lambda_independently():
    lag = LagrangeMultiplier(delta=[0.025, 0.05], lambda_0=[1.0, 0.5], lr=[0.02, 0.5])
    lam = lag.update(torch.tensor([0.125, 0.05]))  # first violated, second exactly at d_max
    assert math.isclose(lam[0].item(), 1.0 + 0.02 * 0.1, rel_tol=1e-6)
    assert math.isclose(lam[1].item(), 0.5, rel_tol=1e-6)
    lam = lag.update(torch.tensor([0.025, 0.25]))  # first at delta, second violated
    assert math.isclose(lam[0].item(), 1.002, rel_tol=1e-6)
    assert math.isclose(lam[1].item(), 0.5 + 0.5 * 0.2, rel_tol=1e-6)
    lam = lag.update(torch.tensor([0.0, 0.0]))  # both satisfied: each falls with its own step
    assert math.isclose(lam[0].item(), 1.002 - 0.02 * 0.025, rel_tol=1e-6)
    assert math.isclose(lam[1].item(), 0.6 - 0.5 * 0.05, rel_tol=1e-6)


def test_trainer_multiplier_has_two_constraints_and_moves_them_separately(tmp_path):
    # D far above d_max raises lambda_2; safe episodes (anchor far inside) lower lambda_1
    cfg = small_cfg(**{"constraint.kind": "lagrangian", "constraint.d_max": 1e-6,
                       "constraint.lambda_0": 0.3, "constraint.lr": 2.0,
                       "constraint.measure": "sampled", "curriculum.anchor": [2.0, 0.0, 5.0, 0.0],
                       "curriculum.decay_iterations": 100})
    tr = PPOLagrangianTrainer(cfg, tmp_path)
    assert tr.multiplier.n == 2 and tr.multiplier.delta.tolist() == pytest.approx([0.025, 1e-6])
    lam0 = tr.multiplier.lambda_.tolist()
    m = tr.step()
    lam1 = tr.multiplier.lambda_.tolist()
    tr.shutdown()
    c, d = m["train/discounted_cost"], m["train/reference_variation"]
    assert math.isclose(lam1[0], max(0.0, lam0[0] + 0.02 * (c - 0.025)), rel_tol=1e-5)
    assert math.isclose(lam1[1], lam0[1] + 2.0 * (d - 1e-6), rel_tol=1e-5)
    assert lam1[0] < lam0[0] < lam0[1] + 1 < lam1[1] + 1
    assert m["train/lambda_reference"] == pytest.approx(0.3)


@pytest.mark.parametrize("settings", [TrainConfig,
                                      lambda: compose_settings("train", ["logger=none"])],
                         ids=["schema", "conf/train.yaml"])
def test_multiplier_kwargs_default_is_the_plain_single_constraint(settings):
    cfg = settings()
    kw = multiplier_kwargs(cfg)
    assert kw["delta"] == 0.025 and kw["lambda_max"] is None
    assert LagrangeMultiplier(**kw).n == 1
    cfg.constraint.kind, cfg.lagrangian.lr_up, cfg.constraint.lambda_max = "lagrangian", 1.5, 9.0
    kw = multiplier_kwargs(cfg)
    assert kw["lr_up"] == [1.5, 0.05] and kw["lambda_max"] == [math.inf, 9.0]
    cfg.lagrangian.mode = "pid"
    lag = LagrangeMultiplier(**multiplier_kwargs(cfg))
    lag.update(torch.tensor([0.025, 0.18]))  # PID with kp = kd = 0 on D: dual ascent, step lr
    assert lag.lambda_[1].item() == pytest.approx(0.05 * 0.1)


def test_reference_increments_first_step_and_episode_boundaries():
    ref = torch.tensor([[0.0, 0.1, -0.1, -0.1, 0.3]])
    assert reference_increments(ref)[0].tolist() == pytest.approx([0.0, 0.1, 0.2, 0.0, 0.4])
    traj = torch.tensor([[3, 3, 3, 4, 4]])
    assert reference_increments(ref, traj)[0].tolist() == pytest.approx([0.0, 0.1, 0.2, 0.0, 0.4])
    traj = torch.tensor([[3, 3, 4, 4, 4]])
    assert reference_increments(ref, traj)[0].tolist() == pytest.approx([0.0, 0.1, 0.0, 0.0, 0.4])


def _batch(n=2, t=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    done = torch.zeros(n, t, 1, dtype=torch.bool)
    done[:, -1] = True
    obs = torch.rand(n, t + 1, 4, generator=g) * 8
    return TensorDict({
        "observation": obs[:, :-1],
        "next": {"observation": obs[:, 1:], "reward": torch.randn(n, t, 1, generator=g),
                 "cost": (torch.rand(n, t, 1, generator=g) > 0.5).float(), "done": done,
                 "terminated": torch.zeros_like(done), "truncated": done.clone()},
    }, [n, t])


def test_penalised_reward_with_two_constraints_and_with_a_fixed_penalty():
    td = _batch()
    actor, critic = make_actor([-5.0, -0.1], [5.0, 0.1]), make_critic()
    with torch.no_grad():
        actor(td)
    inc = torch.rand(2, 6, 1)
    td.set(("next", "constraint_costs"), torch.cat([td["next", "cost"], inc], -1))
    lag = LagrangeMultiplier(delta=[0.025, 0.1], lambda_0=[2.0, 3.0])
    PPOLagrangianLoss(actor, critic, lag, reward_scale=0.5).compute_advantage(td)
    expected = 0.5 * (td["next", "reward"] - 2.0 * td["next", "cost"] - 3.0 * inc)
    torch.testing.assert_close(td["next", "penalized_reward"], expected)
    # the penalty form: one multiplier, a fixed extra term in the batch
    td2 = _batch()
    with torch.no_grad():
        actor(td2)
    td2.set(("next", "reward_penalty"), 0.7 * inc)
    PPOLagrangianLoss(actor, critic, LagrangeMultiplier(lambda_0=2.0),
                      reward_scale=0.5).compute_advantage(td2)
    expected = 0.5 * (td2["next", "reward"] - 0.7 * inc - 2.0 * td2["next", "cost"])
    torch.testing.assert_close(td2["next", "penalized_reward"], expected)
    # two constraints without their costs in the batch, or with a cost critic: clear errors
    with pytest.raises(KeyError, match="constraint_costs"):
        PPOLagrangianLoss(actor, critic, lag).compute_advantage(_batch())
    with pytest.raises(ValueError, match="one constraint"):
        PPOLagrangianLoss(actor, critic, lag, cost_critic=make_critic(out_key="cost_value"),
                          mode="cost_critic")


@pytest.mark.parametrize("kind, penalize", [("lagrangian", "reward"), ("lagrangian", "policy"),
                                            ("penalty", "reward"), ("penalty", "policy")])
def test_each_form_trains_and_logs_its_terms(kind, penalize, tmp_path):
    cfg = small_cfg(**{"constraint.kind": kind, "constraint.penalize": penalize,
                       "constraint.coeff": 0.5, "constraint.lambda_0": 0.5})
    tr = PPOLagrangianTrainer(cfg, tmp_path)
    m = tr.step()
    tr.shutdown()
    assert m["train/reference_variation"] > 0
    assert ("train/loss_reference_smoothness" in m) == (penalize == "policy")
    assert ("train/lambda_reference" in m) == (kind == "lagrangian")
    assert all(math.isfinite(v) for v in m.values() if isinstance(v, float))


def test_policy_form_term_is_differentiable(tmp_path):
    cfg = small_cfg(**{"constraint.kind": "penalty", "constraint.coeff": 1.0})
    tr = PPOLagrangianTrainer(cfg, tmp_path)
    batch = next(iter(tr.collector))
    tr._reference_costs(batch, batch["next", "cost"][..., 0])
    smooth = tr._reference_smoothness(batch.reshape(-1)[:30])
    smooth.backward()
    grads = [p.grad for p in tr.actor.parameters() if p.grad is not None]
    tr.shutdown()
    assert smooth.item() >= 0 and grads and any(g.abs().sum() > 0 for g in grads)


def test_the_default_training_path_has_no_reference_terms(tmp_path):
    tr = PPOLagrangianTrainer(small_cfg(), tmp_path)
    m = tr.step()
    tr.shutdown()
    assert tr.multiplier.n == 1
    assert not any("reference_variation" in k and k.startswith("train/") for k in m)
    assert tr._smoothness_coeff() is None


def _compose(overrides):
    return compose("train", ["logger=none"] + overrides)


@pytest.mark.parametrize("name, kind", [("reference_variation", "lagrangian"),
                                        ("reference_penalty", "penalty"), ("none", "none")])
def test_named_configs_compose(name, kind):
    cfg = to_settings(_compose([f"constraint={name}"]), TrainConfig)
    assert cfg.constraint.kind == kind
    assert to_settings(_compose([]), TrainConfig).constraint.kind == "none"


@pytest.mark.parametrize("override, key", [
    (["constraint=reference_variation", "algo.loss_mode=cost_critic"], "constraint.kind"),
    (["constraint.d_max=0"], "constraint.d_max"),
    (["constraint.penalize=both"], "constraint.penalize"),
    (["safety.route=best"], "safety.route"),
])
def test_bad_constraint_values_are_clear_errors(override, key):
    with pytest.raises(ConfigError, match=f"invalid config value {key}="):
        to_settings(_compose(override), TrainConfig)
