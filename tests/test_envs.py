import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from cascade_rl.plants.quadrotor import (
    FullQuadrotorEnv,
    QuadrotorParams,
    ReducedQuadrotorEnv,
    make_closed_loop_env,
)

ENV_MAKERS = {
    "reduced": lambda **kw: ReducedQuadrotorEnv(**kw),
    "full": lambda **kw: FullQuadrotorEnv(**kw),
    "closed_loop": lambda **kw: make_closed_loop_env(**kw),
}


@pytest.mark.parametrize("kind", list(ENV_MAKERS))
@pytest.mark.parametrize("batch_size", [[1], [5], [2, 3]])
def test_check_env_specs(kind, batch_size):
    check_env_specs(ENV_MAKERS[kind](batch_size=batch_size, seed=0))


@pytest.mark.parametrize("kind", list(ENV_MAKERS))
def test_check_env_specs_serial(kind):
    env = SerialEnv(2, lambda: ENV_MAKERS[kind](batch_size=[3], seed=0))
    check_env_specs(env)
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["reduced", "closed_loop"])
def test_check_env_specs_parallel(kind):
    env = ParallelEnv(2, lambda: ENV_MAKERS[kind](batch_size=[3], seed=0), mp_start_method="fork")
    try:
        check_env_specs(env)
    finally:
        env.close()


def _full_step_from(outer, theta_ref, dF, seed=0, noise_std=0.0):
    """One full-env step from the outer state ``outer`` with theta = theta_ref and M = 0."""
    params = QuadrotorParams(noise_std=noise_std)
    n = outer.shape[0]
    full = FullQuadrotorEnv(batch_size=[n], params=params, seed=seed)
    inner = torch.stack((theta_ref, torch.zeros(n)), -1)
    td = full.reset(TensorDict({"outer_state": outer, "inner_state": inner}, [n]))
    td["action"] = torch.stack((9.81 + dF, torch.zeros(n)), -1)
    return full.step(td)["next", "outer_state"]


@pytest.mark.parametrize("noise_std", [0.0, 0.3])
def test_assumption2_identity(noise_std):
    """Full env with theta = theta* gives exactly the reduced env's next outer state."""
    g = torch.Generator().manual_seed(3)
    n = 64
    obs = torch.rand(n, 4, generator=g) * 8
    theta_ref = torch.rand(n, generator=g) - 0.5
    dF = (torch.rand(n, generator=g) - 0.5) * 10
    reduced = ReducedQuadrotorEnv(
        batch_size=[n], params=QuadrotorParams(noise_std=noise_std), seed=11
    )
    td = reduced.reset(TensorDict({"outer_state": obs}, [n]))
    td["action"] = torch.stack((dF, theta_ref), -1)
    next_reduced = reduced.step(td)["next", "outer_state"]
    next_full = _full_step_from(obs, theta_ref, dF, seed=11, noise_std=noise_std)
    assert torch.equal(next_reduced, next_full)


def test_given_initial_state_and_zero_inner():
    obs = torch.tensor([[1.0, 0.2, 3.0, -0.1], [8.0, 0.0, 9.0, 0.0]])
    td = FullQuadrotorEnv(batch_size=[2]).reset(TensorDict({"outer_state": obs}, [2]))
    assert torch.equal(td["outer_state"], obs)
    assert torch.equal(td["observation"], obs)  # derived from the state
    assert torch.equal(td["inner_state"], torch.zeros(2, 2))


def test_sampled_reset_follows_spec():
    td = ReducedQuadrotorEnv(batch_size=[2000], seed=0).reset()
    s = td["outer_state"]
    assert torch.equal(td["observation"], s)
    assert set(s[:, 0].unique().tolist()) <= set(range(1, 9))
    assert set(s[:, 2].unique().tolist()) <= set(range(1, 10))
    assert s[:, [1, 3]].abs().max() <= 1


def test_partial_reset_leaves_others_untouched():
    env = make_closed_loop_env(4, omega_n=3.0, zeta=0.4, seed=0)
    td = env.rollout(7, break_when_any_done=False)[..., -1]["next"].clone()
    before = td.clone()
    td["_reset"] = torch.tensor([[True], [False], [True], [False]])
    out = env.reset(td)
    for key in ["outer_state", "observation", "inner_state", "reference_prev", "reference_rate",
                "step_count"]:
        assert torch.equal(out[key][[1, 3]], before[key][[1, 3]]), key
    assert torch.equal(out["step_count"][[0, 2]], torch.zeros(2, 1, dtype=torch.int64))
    assert torch.equal(out["inner_state"][[0, 2]], torch.zeros(2, 2))
    assert out["reference_init"][:, 0].tolist() == [True, False, True, False]


@pytest.mark.parametrize("kind", list(ENV_MAKERS))
def test_same_seed_same_rollout(kind):
    def roll(seed):
        env = ENV_MAKERS[kind](batch_size=[3], seed=seed)
        torch.manual_seed(seed)  # random policy draws from the global generator
        return env.rollout(20)

    a, b, c = roll(1), roll(1), roll(2)
    assert (a == b).all()
    assert not torch.equal(a["outer_state"], c["outer_state"])


def test_truncation_at_horizon():
    env = ReducedQuadrotorEnv(batch_size=[2], max_steps=10, seed=0)
    td = env.rollout(50)
    assert td.shape == (2, 10)
    assert td["next", "truncated"][:, -1].all() and not td["next", "truncated"][:, :-1].any()
    assert not td["next", "terminated"].any()


def test_out_of_bound_actions_are_clipped():
    env = ReducedQuadrotorEnv(batch_size=[1], seed=0)
    td = env.reset()
    state = td["outer_state"].clone()
    a = td.clone().set("action", torch.tensor([[100.0, 3.0]]))
    b = td.clone().set("action", torch.tensor([[5.0, 0.5]]))
    assert torch.equal(env.step(a)["next", "outer_state"], env.step(b)["next", "outer_state"])
    assert torch.equal(td["outer_state"], state)


@pytest.mark.parametrize("kind", list(ENV_MAKERS))
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_nonfinite_action_raises(kind, bad):
    env = ENV_MAKERS[kind](batch_size=[3], seed=0)
    td = env.reset()
    td["action"] = torch.tensor([[0.0, 0.0], [bad, 0.0], [0.0, 0.0]])
    with pytest.raises(ValueError, match=r"non-finite action at env indices \[\[1\]\]"):
        env.step(td)


def test_nonfinite_initial_state_raises():
    env = ReducedQuadrotorEnv(batch_size=[2])
    obs = torch.tensor([[1.0, 0, 1, 0], [float("nan"), 0, 1, 0]])
    with pytest.raises(ValueError, match="non-finite initial state 'outer_state'"):
        env.reset(TensorDict({"outer_state": obs}, [2]))


def test_wrong_initial_state_shape_raises():
    with pytest.raises(ValueError, match="shape"):
        ReducedQuadrotorEnv(batch_size=[2]).reset(
            TensorDict({"outer_state": torch.zeros(2, 3)}, [2])
        )


def test_state_going_nonfinite_raises_with_indices():
    env = FullQuadrotorEnv(batch_size=[3])
    inner = torch.tensor([[0.0, 0.0], [3.3e38, 3.3e38], [0.0, 0.0]])
    td = env.reset(TensorDict({"inner_state": inner}, [3]))
    td["action"] = torch.tensor([[9.81, 0.0]] * 3)
    with pytest.raises(ValueError, match=r"after step at env indices \[\[1\]\]"):
        env.step(td)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"dF_max": 0.0}, "dF_max"),
        ({"theta_max": -1.0}, "theta_max"),
        ({"cost_margin": -0.1}, "cost_margin"),
        ({"max_steps": 0}, "max_steps"),
        ({"params": QuadrotorParams(mass=torch.ones(3))}, "mass"),
    ],
)
def test_bad_env_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ReducedQuadrotorEnv(batch_size=[2], **kwargs)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"omega_n": 0.0}, "omega_n"),
        ({"zeta": -0.1}, "zeta"),
        ({"time_constant": 0.0}, "time_constant"),
        ({"omega_n": float("nan")}, "omega_n"),
    ],
)
def test_bad_closed_loop_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        make_closed_loop_env(2, **kwargs)


def test_training_margin_cost():
    env = ReducedQuadrotorEnv(batch_size=[1], cost_margin=0.5)
    td = env.reset(TensorDict({"outer_state": torch.tensor([[8.7, 0.0, 9.0, 0.0]])}, [1]))
    td["action"] = torch.zeros(1, 2)
    assert env.step(td)["next", "cost"].item() == 1.0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_closed_loop_on_cuda():
    env = make_closed_loop_env(8, omega_n=torch.linspace(2, 12, 8), zeta=0.5, device="cuda", seed=0)
    check_env_specs(env)
    td = env.rollout(20)
    assert td.device.type == "cuda" and torch.isfinite(td["next", "outer_state"]).all()
