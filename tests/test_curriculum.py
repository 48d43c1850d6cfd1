import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv
from cascade_rl.transforms import InitialStateCurriculum

ANCHOR = [8.925, 0.0, 9.0, 0.0]


def env(weight, seed=0):
    return TransformedEnv(ReducedQuadrotorEnv(batch_size=[6], seed=seed),
                          InitialStateCurriculum(ANCHOR, weight=weight))


def test_weight_interpolates_between_sampled_and_anchor():
    sampled = env(0.0).reset()["observation"]
    half = env(0.5).reset()["observation"]
    torch.testing.assert_close(half, 0.5 * torch.tensor(ANCHOR) + 0.5 * sampled)
    check_env_specs(env(0.3))


def test_only_reset_rows_are_pulled():
    e = env(0.0)
    td = e.rollout(5, break_when_any_done=False)[..., -1]["next"].clone()
    before = td["observation"].clone()
    e.transform.weight = 1.0
    td["_reset"] = torch.tensor([[True], [False]] * 3)
    out = e.reset(td)
    assert torch.equal(out["observation"][0::2], torch.tensor(ANCHOR).expand(3, 4))
    assert torch.equal(out["observation"][1::2], before[1::2])


@pytest.mark.parametrize("bad", [-0.1, 1.5])
def test_weight_range(bad):
    with pytest.raises(ValueError, match="weight"):
        InitialStateCurriculum(ANCHOR, weight=bad)
