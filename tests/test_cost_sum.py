"""CostSum: the per-episode sum of the safety cost ("cost" is an observation, not a reward)."""

from functools import partial

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import RewardSum, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from cascade_rl.plants.motor_cart import ReducedMotorCartEnv
from cascade_rl.plants.motor_cart import make_closed_loop_env as cart_closed_loop
from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv, make_closed_loop_env
from cascade_rl.transforms import CostSum

#: rows that start beyond the wall, near it and far from it (p_x > 9 is unsafe)
QUAD_S0 = torch.tensor([[9.5, 0.0, 9.0, 0.0], [8.9, 1.0, 9.0, 0.0], [2.0, 0.0, 5.0, 0.0]])
#: the cart's wall is at x = 1
CART_S0 = torch.tensor([[1.5, 0.0], [0.9, 1.0], [-1.5, 0.0]])

ENVS = {
    "quad_reduced": (partial(ReducedQuadrotorEnv, batch_size=[3], seed=0), QUAD_S0),
    "quad_closed_loop": (partial(make_closed_loop_env, 3, seed=0), QUAD_S0),
    "cart_reduced": (partial(ReducedMotorCartEnv, batch_size=[3], seed=0), CART_S0),
    "cart_closed_loop": (partial(cart_closed_loop, 3, seed=0), CART_S0),
}


def rollout_from(env, s0, steps, **kw):
    """``steps`` steps with a zero action from the outer states ``s0``."""
    n_a = env.action_spec.shape[-1]

    def policy(td):
        return td.set("action", torch.zeros(*td.batch_size, n_a))

    start = env.reset(TensorDict({"outer_state": s0}, env.batch_size))
    return env.rollout(steps, policy, tensordict=start, auto_reset=False, **kw)


def episode_sums(cost, done):
    """The expected running sum along the last-but-one dim, restarted after each done step."""
    out, running = torch.zeros_like(cost), torch.zeros_like(cost[..., 0, :])
    for t in range(cost.shape[-2]):
        running = running + cost[..., t, :]
        out[..., t, :] = running
        running = torch.where(done[..., t, :], torch.zeros_like(running), running)
    return out


@pytest.mark.parametrize("name", list(ENVS))
def test_episode_cost_is_the_running_sum_of_the_cost(name):
    make, s0 = ENVS[name]
    env = TransformedEnv(make(), CostSum())
    check_env_specs(env)
    td = rollout_from(env, s0, 12)
    cost = td["next", "cost"]
    assert cost.sum() > 0 and (cost[:, -1] == 0).any()  # the sum has something to do
    assert torch.equal(td["next", "episode_cost"], cost.cumsum(-2))
    assert not td["episode_cost"][:, 0].any()  # 0 at reset
    assert torch.equal(td["episode_cost"][:, 1:], td["next", "episode_cost"][:, :-1])
    # the reward is untouched and still the only reward entry
    assert env.reward_key == "reward" and env.reward_keys == ["reward"]
    assert "episode_cost" in env.observation_spec.keys()
    assert "episode_cost" not in env.full_reward_spec.keys()
    plain = rollout_from(make(), s0, 12)
    assert torch.equal(td["next", "reward"], plain["next", "reward"])
    assert torch.equal(td["next", "outer_state"], plain["next", "outer_state"])


def test_cost_sum_and_reward_sum_side_by_side():
    env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[3], seed=0), CostSum())
    env.append_transform(RewardSum())
    check_env_specs(env)
    td = rollout_from(env, QUAD_S0, 6)
    torch.testing.assert_close(td["next", "episode_reward"], td["next", "reward"].cumsum(-2))
    assert torch.equal(td["next", "episode_cost"], td["next", "cost"].cumsum(-2))


def test_partial_reset_zeroes_only_the_reset_rows():
    env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[3], seed=0), CostSum())
    last = rollout_from(env, QUAD_S0, 5)[:, -1]["next"].clone()
    before = last["episode_cost"].clone()
    assert (before[:2] > 0).all()
    last["_reset"] = torch.tensor([[True], [False], [True]])
    out = env.reset(last)
    assert out["episode_cost"][:, 0].tolist() == [0.0, before[1, 0].item(), 0.0]
    assert not env.reset()["episode_cost"].any()  # a full reset zeroes every row


def test_auto_reset_inside_a_rollout_restarts_the_sum():
    env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[3], max_steps=4, seed=0), CostSum())
    s0 = QUAD_S0.clone()
    start = env.reset(TensorDict({"outer_state": s0}, [3]))
    td = env.rollout(10, lambda td: td.set("action", torch.zeros(3, 2)), tensordict=start,
                     auto_reset=False, break_when_any_done=False)
    done = td["next", "done"]
    assert done[:, 3].all() and done[:, 7].all()
    want = episode_sums(td["next", "cost"], done)
    assert torch.equal(td["next", "episode_cost"], want)
    assert not td["episode_cost"][:, 4].any() and not td["episode_cost"][:, 8].any()
    # row 0 hovers beyond the wall (cost 1 per step) until the auto-reset samples a safe start
    assert td["next", "episode_cost"][0, :, 0].tolist() == [1, 2, 3, 4] + [0] * 6


@pytest.mark.parametrize("inside", [True, False], ids=["in_workers", "around_serial"])
def test_cost_sum_in_a_serial_env(inside):
    def make():
        base = make_closed_loop_env(3, max_steps=4, seed=0)
        return TransformedEnv(base, CostSum()) if inside else base

    serial = SerialEnv(2, make)
    env = serial if inside else TransformedEnv(serial, CostSum())
    try:
        check_env_specs(env)
        s0 = torch.stack([QUAD_S0, QUAD_S0.flip(0)])
        start = env.reset(TensorDict({"outer_state": s0}, [2, 3]))
        td = env.rollout(7, lambda td: td.set("action", torch.zeros(2, 3, 2)), tensordict=start,
                         auto_reset=False, break_when_any_done=False)
        cost, done = td["next", "cost"], td["next", "done"]
        assert cost.sum() > 0 and done[:, :, 3].all()
        assert torch.equal(td["next", "episode_cost"], episode_sums(cost, done))
        # worker 1 started from worker 0's states in reverse row order
        assert torch.equal(td["next", "episode_cost"][1], td["next", "episode_cost"][0].flip(0))
        # a partial reset through the workers
        last = td[:, :, 2]["next"].clone()
        last["_reset"] = torch.tensor([[True, False, False], [False, False, True]])[..., None]
        out = env.reset(last)
        assert out["episode_cost"][0, 0].item() == 0.0 and out["episode_cost"][1, 2].item() == 0
        assert torch.equal(out["episode_cost"][0, 1:], last["episode_cost"][0, 1:])
        assert torch.equal(out["episode_cost"][1, :2], last["episode_cost"][1, :2])
    finally:
        serial.close()


def test_cost_sum_of_another_observation():
    """Any observation entry can be summed, e.g. the inner loop's tracking error."""
    env = TransformedEnv(cart_closed_loop(2, seed=0),
                         CostSum(in_keys=["tracking_error"], out_keys=["episode_tracking"]))
    check_env_specs(env)
    td = env.rollout(5, lambda td: td.set("action", torch.ones(2, 1)))
    torch.testing.assert_close(td["next", "episode_tracking"],
                               td["next", "tracking_error"].cumsum(-2))


def test_cost_sum_names_a_missing_entry():
    env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[2], seed=0),
                         CostSum(in_keys=["no_such_cost"]))
    with pytest.raises(ValueError, match="'no_such_cost' is not an observation entry"):
        env.reset()
