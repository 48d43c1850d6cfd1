import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives.value.functional import generalized_advantage_estimate

from cascade_rl.objectives import LagrangeMultiplier, PPOLagrangianLoss
from cascade_rl.policy.network import make_actor, make_critic


def batch(n=3, t=10, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(n, t + 1, 4, generator=g) * 8
    done = torch.zeros(n, t, 1, dtype=torch.bool)
    done[:, -1] = True
    td = TensorDict({
        "observation": obs[:, :-1],
        "next": {"observation": obs[:, 1:], "reward": torch.randn(n, t, 1, generator=g),
                 "cost": (torch.rand(n, t, 1, generator=g) > 0.7).float(), "done": done,
                 "terminated": torch.zeros_like(done), "truncated": done.clone()},
    }, [n, t])
    actor = make_actor([-5.0, -0.1], [5.0, 0.1])
    with torch.no_grad():
        actor(td)
    return td, actor


def gae(td, critic, reward, key, gamma=0.994, lmbda=0.95):
    with torch.no_grad():
        v = critic(td.select("observation").clone()).get(key)
        nv = critic(td["next"].select("observation").clone()).get(key)
    adv, _ = generalized_advantage_estimate(gamma, lmbda, v, nv, reward,
                                            td["next", "done"], td["next", "terminated"])
    return adv


def test_cost_critic_advantage_combination():
    td, actor = batch()
    critic, cost_critic = make_critic(), make_critic(out_key="cost_value")
    lam = LagrangeMultiplier(lambda_0=2.0)
    loss = PPOLagrangianLoss(actor, critic, lam, cost_critic=cost_critic, mode="cost_critic",
                             reward_scale=0.1)
    loss.compute_advantage(td)
    a_r = gae(td, critic, 0.1 * td["next", "reward"], "state_value")
    a_c = gae(td, cost_critic, 0.1 * td["next", "cost"], "cost_value")
    torch.testing.assert_close(td["advantage"], (a_r - 2.0 * a_c) / 3.0)
    out = loss(td.reshape(-1))
    assert set(out.keys()) >= {"loss_objective", "loss_critic", "loss_cost_critic"}
    assert all(torch.isfinite(v).all() for v in out.values())


def test_penalized_reward_uses_current_lambda():
    td, actor = batch()
    critic = make_critic()
    lam = LagrangeMultiplier(lambda_0=3.0)
    loss = PPOLagrangianLoss(actor, critic, lam, reward_scale=0.5)
    loss.compute_advantage(td)
    torch.testing.assert_close(td["next", "penalized_reward"],
                               0.5 * (td["next", "reward"] - 3.0 * td["next", "cost"]))
    torch.testing.assert_close(td["advantage"],
                               gae(td, critic, td["next", "penalized_reward"], "state_value"))
    out = loss(td.reshape(-1))
    (out["loss_objective"] + out["loss_critic"]).backward()
    assert any(p.grad is not None for p in actor.parameters())


@pytest.mark.parametrize("kwargs, match", [({"mode": "x"}, "mode"), ({"gamma": 0.0}, "gamma"),
                                           ({"clip_epsilon": 2.0}, "clip_epsilon"),
                                           ({"reward_scale": 0.0}, "reward_scale"),
                                           ({"mode": "cost_critic"}, "cost_critic")])
def test_bad_loss_arguments(kwargs, match):
    _, actor = batch()
    with pytest.raises(ValueError, match=match):
        PPOLagrangianLoss(actor, make_critic(), LagrangeMultiplier(), **kwargs)
