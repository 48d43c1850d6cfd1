import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, RewardSum, TransformedEnv
from torchrl.envs.utils import check_env_specs

from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv
from cascade_rl.transforms import InitialStateCurriculum

ANCHOR = [8.925, 0.0, 9.0, 0.0]


def env(weight, seed=0):
    return TransformedEnv(ReducedQuadrotorEnv(batch_size=[6], seed=seed),
                          InitialStateCurriculum(ANCHOR, weight=weight))


def test_weight_interpolates_between_sampled_and_anchor():
    sampled = env(0.0).reset()["outer_state"]
    half = env(0.5).reset()
    # the pull acts on the state; the observation is derived from the pulled state again
    torch.testing.assert_close(half["outer_state"], 0.5 * torch.tensor(ANCHOR) + 0.5 * sampled)
    assert torch.equal(half["observation"], half["outer_state"])
    check_env_specs(env(0.3))


def test_pulled_state_is_what_the_env_steps_from():
    e = env(1.0)
    td = e.reset().set("action", torch.zeros(6, 2))
    plain = ReducedQuadrotorEnv(batch_size=[6], seed=0)
    start = plain.reset(TensorDict({"outer_state": torch.tensor(ANCHOR).expand(6, 4)}, [6]))
    want = plain.step(start.set("action", torch.zeros(6, 2)))["next", "outer_state"]
    assert torch.equal(e.step(td)["next", "outer_state"], want)


def test_only_reset_rows_are_pulled():
    e = env(0.0)
    td = e.rollout(5, break_when_any_done=False)[..., -1]["next"].clone()
    before = td.clone()
    e.transform.weight = 1.0
    td["_reset"] = torch.tensor([[True], [False]] * 3)
    out = e.reset(td)
    for key in ("outer_state", "observation"):
        assert torch.equal(out[key][0::2], torch.tensor(ANCHOR).expand(3, 4)), key
        assert torch.equal(out[key][1::2], before[key][1::2]), key


def test_curriculum_after_another_transform():
    e = TransformedEnv(ReducedQuadrotorEnv(batch_size=[2], seed=0),
                       Compose(RewardSum(), InitialStateCurriculum(ANCHOR, weight=1.0)))
    # the observation is re-derived by the cascade env under the Compose
    assert torch.equal(e.reset()["observation"], torch.tensor(ANCHOR).expand(2, 4))


@pytest.mark.parametrize("bad", [-0.1, 1.5])
def test_weight_range(bad):
    with pytest.raises(ValueError, match="weight"):
        InitialStateCurriculum(ANCHOR, weight=bad)
    c = InitialStateCurriculum(ANCHOR)
    with pytest.raises(ValueError, match="weight"):
        c.weight = bad
