"""The env contract: the physical state lives under "outer_state"/"inner_state", "observation" is
a copy derived from it and never read back (docs/envs.md).

So any stock TorchRL transform that rewrites "observation" (normalisation, clipping, frame
stacking) changes what the policy sees and nothing else: the state trajectory of a fixed action
sequence is bit-identical with and without it. Also here: resets from a given state,
``env.reward_key``, ``clone()`` of every cascade transform, and the named access of a
``ClosedLoopEnv`` after the transform chain was edited.
"""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import (
    CatFrames,
    ClipTransform,
    Compose,
    ObservationNorm,
    RewardSum,
    TransformedEnv,
    VecNorm,
    VecNormV2,
)
from torchrl.envs.utils import check_env_specs

from cascade_rl.envs import ClosedLoopEnv
from cascade_rl.plants.motor_cart import FullMotorCartEnv, ReducedMotorCartEnv
from cascade_rl.plants.motor_cart import make_closed_loop_env as cart_closed_loop
from cascade_rl.plants.quadrotor import (
    FullQuadrotorEnv,
    ReducedQuadrotorEnv,
    make_closed_loop_env,
    reduced_action_spec,
)
from cascade_rl.transforms import (
    CostSum,
    InitialStateCurriculum,
    PDController,
    PDInnerLoop,
    PIController,
    ReferenceRateFilter,
)

B, T = 4, 15
#: outer states with entries outside [-3, 3] in every env, so that ClipTransform binds
QUAD_S0 = torch.tensor([[1.0, 0.2, 3.0, -0.1], [8.0, 0.0, 9.0, 0.0], [4.0, -0.5, 6.0, 0.3],
                        [2.0, 1.0, 8.0, -1.0]])
CART_S0 = torch.tensor([[-5.0, 0.1], [-1.0, 0.0], [0.5, -0.2], [-4.0, 0.3]])

ENVS = {
    "quad_reduced": (lambda: ReducedQuadrotorEnv(batch_size=[B], seed=0), QUAD_S0),
    "quad_full": (lambda: FullQuadrotorEnv(batch_size=[B], seed=0), QUAD_S0),
    "quad_closed_loop": (lambda: make_closed_loop_env(B, seed=0), QUAD_S0),
    "cart_reduced": (lambda: ReducedMotorCartEnv(batch_size=[B], seed=0), CART_S0),
    "cart_closed_loop": (lambda: cart_closed_loop(B, seed=0), CART_S0),
}
# DoubleToFloat is left out: the envs are float32 and TorchRL refuses it on a float32 spec
# ("observation_spec.dtype is not torch.float64"), so there is nothing for it to do.
TRANSFORMS = {
    "observation_norm": lambda: ObservationNorm(loc=-1.0, scale=0.5, in_keys=["observation"]),
    "vec_norm": lambda: VecNorm(in_keys=["observation"]),
    "vec_norm_v2": lambda: VecNormV2(in_keys=["observation"]),
    "clip": lambda: ClipTransform(in_keys=["observation"], low=-3.0, high=3.0),
    "cat_frames": lambda: CatFrames(N=3, dim=-1, in_keys=["observation"]),  # in place
}


def fixed_actions(env, seed=0):
    """``[B, T, n_a]`` actions from a seeded generator, 20 % beyond the bounds (the env clips)."""
    spec = env.action_spec
    low, high = spec.space.low[0], spec.space.high[0]
    u = torch.rand(B, T, low.shape[-1], generator=torch.Generator().manual_seed(seed))
    return low + (high - low) * (1.2 * u - 0.1)


def rollout(env, s0, actions):
    """``env``'s rollout from the outer state ``s0`` under a policy that replays ``actions``
    (indexed by each row's step count)."""
    rows = torch.arange(B)

    def policy(td):
        return td.set("action", actions[rows, td["step_count"][:, 0]])

    start = env.reset(TensorDict({"outer_state": s0}, [B]))
    return env.rollout(T, policy, tensordict=start, auto_reset=False)


def state_keys(env):
    keys = ["outer_state"] + (["inner_state"] if "inner_state" in env.observation_spec else [])
    return [*keys, *[("next", k) for k in keys], ("next", "reward"), ("next", "cost")]


@pytest.mark.parametrize("transform", list(TRANSFORMS))
@pytest.mark.parametrize("name", list(ENVS))
def test_observation_transform_leaves_the_state_trajectory_alone(name, transform):
    make, s0 = ENVS[name]
    plain = make()
    actions = fixed_actions(plain)
    want = rollout(plain, s0, actions)
    # a ClosedLoopEnv appends in place (after its inner loop), a plain env returns a wrapper
    env = make().append_transform(TRANSFORMS[transform]())
    got = rollout(env, s0, actions)
    for key in state_keys(plain):
        assert torch.equal(got[key], want[key]), key
    # ... while the policy's input did change (so this test can fail)
    obs, plain_obs = got["next", "observation"], want["next", "observation"]
    assert obs.shape != plain_obs.shape or not torch.equal(obs, plain_obs)
    assert torch.equal(want["next", "observation"], want["next", "outer_state"])


@pytest.mark.parametrize("transform", list(TRANSFORMS))
@pytest.mark.parametrize("name", list(ENVS))
def test_check_env_specs_under_observation_transforms(name, transform):
    env = TransformedEnv(ENVS[name][0](), TRANSFORMS[transform]())
    check_env_specs(env)
    assert env.reward_key == "reward"


def test_cat_frames_in_place_stacks_the_derived_observation():
    env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[B], seed=0),
                         CatFrames(N=3, dim=-1, in_keys=["observation"]))
    td = rollout(env, QUAD_S0, fixed_actions(env))
    obs = td["next", "observation"]
    assert obs.shape == (B, T, 12)
    # the newest frame is the post-step outer state, the one before it the previous one
    assert torch.equal(obs[..., 8:], td["next", "outer_state"])
    assert torch.equal(obs[:, 1:, 4:8], td["next", "outer_state"][:, :-1])


@pytest.mark.parametrize("name", list(ENVS))
def test_observation_is_never_read_back(name):
    """Overwriting "observation" before a step changes nothing the env computes."""
    make, s0 = ENVS[name]
    env = make()
    actions = fixed_actions(env)[:, 0]
    td = env.reset(TensorDict({"outer_state": s0}, [B])).set("action", actions)
    want = env.step(td.clone())["next"]
    td["observation"] = torch.full_like(td["observation"], 123.0)
    got = env.step(td)["next"]
    for key in state_keys(env):
        if key[0] == "next":
            assert torch.equal(got[key[1:]], want[key[1:]]), key


@pytest.mark.parametrize("name", list(ENVS))
def test_reset_from_a_given_outer_state(name):
    """``env.reset(TensorDict({"outer_state": S0}, B))`` starts there (the documented way);
    a full plant's inner state is zero unless given, and a given "observation" is ignored."""
    make, s0 = ENVS[name]
    env = make()
    td = env.reset(TensorDict({"outer_state": s0, "observation": torch.zeros_like(s0) + 7},
                              [B]))
    assert torch.equal(td["outer_state"], s0)
    assert torch.equal(td["observation"], s0)  # derived from the state, not the given entry
    if "inner_state" in td.keys():
        assert not td["inner_state"].any()
    # under an observation transform the state is still the given one
    normed = make().append_transform(ObservationNorm(loc=0.0, scale=2.0, in_keys=["observation"]))
    td = normed.reset(TensorDict({"outer_state": s0}, [B]))
    assert torch.equal(td["outer_state"], s0) and torch.equal(td["observation"], 2 * s0)


def test_reset_from_a_given_inner_state():
    inner = torch.tensor([[0.1, 0.0], [0.0, -0.2], [0.3, 0.1], [0.0, 0.0]])
    td = make_closed_loop_env(B, seed=0).reset(
        TensorDict({"outer_state": QUAD_S0, "inner_state": inner}, [B]))
    assert torch.equal(td["inner_state"], inner) and torch.equal(td["outer_state"], QUAD_S0)


def test_given_observation_alone_does_not_set_the_state():
    env = ReducedQuadrotorEnv(batch_size=[B], seed=0)
    sampled = env.reset()["outer_state"]
    env.set_seed(0)
    td = env.reset(TensorDict({"observation": QUAD_S0}, [B]))
    assert torch.equal(td["outer_state"], sampled) and not torch.equal(td["outer_state"], QUAD_S0)


@pytest.mark.parametrize("name", [*ENVS, "cart_full"])
def test_reward_key_is_reward(name):
    env = FullMotorCartEnv(batch_size=[B]) if name == "cart_full" else ENVS[name][0]()
    assert env.reward_key == "reward"
    assert env.reward_keys == ["reward"]
    assert "cost" in env.observation_spec.keys() and "cost" not in env.full_reward_spec.keys()
    env = env.append_transform(CostSum())
    assert env.reward_key == "reward" and env.reward_keys == ["reward"]


# ------------------------------------------------------------------------------------ clone()
def _step_env(env):
    td = env.reset()
    return env.step(td.set("action", torch.zeros(env.action_spec.shape)))


def test_pd_inner_loop_clone_is_independent():
    env = make_closed_loop_env(2, omega_n=torch.tensor([3.0, 5.0]), zeta=0.5, seed=0)
    _step_env(env)
    loop = env.inner_loop
    offset = loop.feedthrough_offset.clone()
    clone = loop.clone()
    assert isinstance(clone.controller, PDController) and clone.parent is None
    assert loop.parent is not None
    clone.set_gains(omega_n=torch.tensor([7.0, 8.0]), zeta=0.9)
    clone.feedthrough_offset.add_(1.0)
    clone.controller.inertia.mul_(2.0)
    assert torch.equal(loop.gains["omega_n"], torch.tensor([3.0, 5.0]))
    assert float(loop.gains["zeta"]) == 0.5
    assert torch.equal(loop.feedthrough_offset, offset)
    assert float(loop.controller.inertia) == pytest.approx(0.02)
    # the clone runs in a new env, with its own numbers
    new = TransformedEnv(FullQuadrotorEnv(batch_size=[2], seed=0),
                         Compose(clone, env.reference_filter.clone()))
    check_env_specs(new)
    out = _step_env(new)
    torch.testing.assert_close(out["next", "plant_action"][:, 0], offset + 1.0 + torch.zeros(2))
    assert torch.equal(_step_env(env)["next", "plant_action"][:, 0], offset.expand(2))


def test_pi_inner_loop_clone_is_independent():
    env = cart_closed_loop(3, k_p=1.0, k_i=torch.tensor([2.0, 4.0, 8.0]), seed=0)
    _step_env(env)
    loop = env.inner_loop
    clone = loop.clone()
    assert isinstance(clone.controller, PIController) and clone.parent is None
    clone.set_gains(k_p=3.0, k_i=torch.tensor([1.0, 1.0, 1.0]))
    clone.feedthrough_offset.add_(1.0)
    assert float(loop.gains["k_p"]) == 1.0
    assert torch.equal(loop.gains["k_i"], torch.tensor([2.0, 4.0, 8.0]))
    assert float(loop.feedthrough_offset) == 0.0
    new = TransformedEnv(FullMotorCartEnv(batch_size=[3], seed=0), clone)
    check_env_specs(new)
    td = new.rollout(4, lambda td: td.set("action", torch.ones(3, 1)))
    assert td["next", "controller_state"].shape == (3, 4, 1)
    # the clone's law: u_0 = k_p e_0 + k_i dt e_0 with e_0 = 1 (f = 0, q = 0 at reset)
    torch.testing.assert_close(td["next", "plant_action"][:, 0, 0], torch.full((3,), 3.05))


def test_reference_filter_clone_is_independent():
    env = make_closed_loop_env(2, seed=0, theta_max=0.5)
    _step_env(env)  # the filter has seen this env's bounds
    filt = env.reference_filter
    clone = filt.clone()
    assert isinstance(clone, ReferenceRateFilter) and clone.parent is None
    assert clone._index is not filt._index  # buffers copied, not shared
    # the clone in a new env with a tighter pitch bound clips to the new env's bound
    spec = reduced_action_spec((2,), theta_max=0.2)
    loop = PDInnerLoop(6.0, 0.7, spec, inertia=0.02, feedthrough_offset=9.81,
                       reference_index=[1], control_index=[1], tracked_index=[0], rate_index=[1])
    new = TransformedEnv(FullQuadrotorEnv(batch_size=[2], seed=0), Compose(loop, clone))
    td = new.reset().set("action", torch.tensor([[0.0, 3.0], [0.0, -3.0]]))
    assert new.step(td)["next", "reference_prev"][:, 0].tolist() == pytest.approx([0.2, -0.2])
    td = env.reset().set("action", torch.tensor([[0.0, 3.0], [0.0, -3.0]]))
    assert env.step(td)["next", "reference_prev"][:, 0].tolist() == [0.5, -0.5]
    check_env_specs(new)


def test_curriculum_clone_is_independent():
    anchor = [8.925, 0.0, 9.0, 0.0]
    env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[2], seed=0),
                         InitialStateCurriculum(anchor, weight=1.0))
    curr = env.transform
    clone = curr.clone()
    assert isinstance(clone, InitialStateCurriculum) and clone.parent is None
    clone.weight = 0.0
    clone.anchor.add_(1.0)
    assert curr.weight == 1.0
    assert torch.equal(curr.anchor, torch.tensor(anchor))
    assert torch.equal(env.reset()["outer_state"], torch.tensor(anchor).expand(2, 4))
    clone.weight = 1.0
    new = TransformedEnv(ReducedQuadrotorEnv(batch_size=[3], seed=0), clone)
    check_env_specs(new)
    assert torch.equal(new.reset()["outer_state"], torch.tensor(anchor).expand(3, 4) + 1.0)


def test_cost_sum_clone_works_in_a_new_env():
    env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[2], seed=0), CostSum())
    env.rollout(3)
    clone = env.transform.clone()
    assert isinstance(clone, CostSum) and clone.parent is None
    new = TransformedEnv(ReducedMotorCartEnv(batch_size=[3], seed=0), clone)
    check_env_specs(new)
    td = new.rollout(5, tensordict=new.reset(TensorDict({"outer_state": CART_S0[:3] + 6}, [3])),
                     auto_reset=False)
    assert torch.equal(td["next", "episode_cost"], td["next", "cost"].cumsum(-2))
    assert td["next", "episode_cost"][:, -1].sum() > 0
    assert env.rollout(3)["next", "episode_cost"].shape == (2, 3, 1)


# ---------------------------------------------------------------------------- named access
@pytest.mark.parametrize("where", ["insert", "append"])
def test_named_access_after_editing_the_transform_chain(where):
    env = make_closed_loop_env(B, omega_n=6.0, zeta=0.7, seed=0)
    assert isinstance(env, ClosedLoopEnv)
    loop, filt = env.inner_loop, env.reference_filter
    stock = RewardSum()
    if where == "insert":
        env.insert_transform(0, stock)
        assert env.transform[0] is stock  # positional access would now find the wrong one
    else:
        env.append_transform(stock)
    assert env.inner_loop is loop and env.reference_filter is filt
    actions = fixed_actions(env)
    before = rollout(env, QUAD_S0, actions)
    assert "episode_reward" in before["next"].keys()
    env.set_gains(omega_n=2.0, zeta=0.3)
    assert float(env.gains["omega_n"]) == 2.0
    assert float(loop.gains["zeta"]) == pytest.approx(0.3)
    after = rollout(env, QUAD_S0, actions)
    assert not torch.equal(after["next", "inner_state"], before["next", "inner_state"])
    assert not torch.equal(after["next", "outer_state"], before["next", "outer_state"])
    # the same gains from a fresh env give the same rollout: set_gains is all that changed
    fresh = make_closed_loop_env(B, omega_n=2.0, zeta=0.3, seed=0)
    assert torch.equal(rollout(fresh, QUAD_S0, actions)["next", "outer_state"],
                       after["next", "outer_state"])


def test_named_access_on_the_cart_and_bad_gains():
    env = cart_closed_loop(B, seed=0)
    env.insert_transform(0, ObservationNorm(loc=0.0, scale=2.0, in_keys=["observation"]))
    assert isinstance(env.inner_loop.controller, PIController) and env.reference_filter is None
    actions = fixed_actions(env)
    before = rollout(env, CART_S0, actions)
    env.set_gains(k_p=torch.tensor([0.0, 1.0, 2.0, 3.0]))
    after = rollout(env, CART_S0, actions)
    assert not torch.equal(after["next", "inner_state"], before["next", "inner_state"])
    with pytest.raises(ValueError, match="k_i of shape"):
        env.set_gains(k_i=torch.ones(3))
    with pytest.raises(ValueError, match="unknown gain"):
        env.set_gains(omega_n=1.0)
