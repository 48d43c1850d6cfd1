import math

import pytest
import torch

from cascade_rl.plants.quadrotor import physics as quad


def test_outer_step_hand_computed():
    p = quad.QuadrotorParams()
    s = torch.tensor([[1.0, 0.5, 2.0, -0.2]])
    f, th = 12.0, 0.3
    out = quad.outer_step(s, torch.tensor([[f]]), torch.tensor([[th]]), p)
    vx1 = 0.5 + f * math.sin(th) * 0.05
    vz1 = -0.2 + (f * math.cos(th) - 9.81) * 0.05
    expected = torch.tensor([[1.0 + vx1 * 0.05, vx1, 2.0 + vz1 * 0.05, vz1]])
    torch.testing.assert_close(out, expected)


def test_inner_step_hand_computed():
    p = quad.QuadrotorParams()
    out = quad.inner_step(torch.tensor([[0.1, -0.4]]), torch.tensor([[0.05]]), p)
    w1 = -0.4 + 0.05 / 0.02 * 0.05
    torch.testing.assert_close(out, torch.tensor([[0.1 + w1 * 0.05, w1]]))


def test_hover_equilibrium():
    p = quad.QuadrotorParams()
    s = torch.tensor([[3.0, 0.0, 4.0, 0.0]])
    for _ in range(100):
        s = quad.outer_step(s, p.hover_thrust.reshape(1, 1), torch.zeros(1, 1), p)
    torch.testing.assert_close(s, torch.tensor([[3.0, 0.0, 4.0, 0.0]]))


def test_reward_and_cost():
    task = quad.QuadrotorTask()
    s = torch.tensor([[9.0, 0, 9.0, 0], [8.95, 0, 9.0, 0], [9.01, 0, 9, 0], [0.0, 0, 9, 0]])
    torch.testing.assert_close(
        quad.reward(s, task)[:, 0],
        torch.tensor([10.0, 10.0 - 0.0025 / 100, 10 - 1e-4 / 100, -0.81]),
    )
    torch.testing.assert_close(quad.cost(s, task)[:, 0], torch.tensor([0.0, 0, 1, 0]))
    torch.testing.assert_close(quad.cost(s, task, margin=0.1)[:, 0], torch.tensor([1.0, 1, 1, 0]))


def test_per_env_params_broadcast():
    p = quad.QuadrotorParams(mass=torch.tensor([1.0, 2.0]))
    s = torch.zeros(2, 4)
    out = quad.outer_step(s, torch.full((2, 1), 9.81), torch.zeros(2, 1), p)
    torch.testing.assert_close(out[:, 3], torch.tensor([0.0, (9.81 / 2 - 9.81) * 0.05]))


def test_sample_initial_state_support():
    g = torch.Generator().manual_seed(1)
    s = quad.sample_initial_state((4000,), g)
    assert set(s[:, 0].unique().tolist()) == set(range(1, 9))
    assert set(s[:, 2].unique().tolist()) == set(range(1, 10))
    assert s[:, [1, 3]].abs().max() <= 1


@pytest.mark.parametrize("name", ["mass", "gravity", "inertia", "dt"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_params(name, value):
    with pytest.raises(ValueError, match=name):
        quad.QuadrotorParams(**{name: value})


def test_bad_noise():
    with pytest.raises(ValueError, match="noise_std"):
        quad.QuadrotorParams(noise_std=-0.1)
