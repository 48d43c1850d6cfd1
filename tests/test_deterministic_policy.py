"""The deterministic action's tanh kernels (cascade_rl/policy/deterministic.py): the folded
sigmoid is the same function as torch.tanh to float32 rounding, the module and the tensor path
agree bit for bit under each, and a bad kernel is refused by name."""

from __future__ import annotations

import copy
import pickle

import pytest
import torch
from policy_helpers import save_test_policy
from tensordict import TensorDict

from cascade_rl.config.checks import ConfigError
from cascade_rl.config.settings import compose_settings
from cascade_rl.plants import get_plant
from cascade_rl.policy.deterministic import deterministic_action
from cascade_rl.policy.file import DeterministicPolicy, load_eval_policy
from cascade_rl.policy.network import make_actor

PLANTS = ["quadrotor", "motor_cart"]


def _actor(name: str, spread: float):
    plant = get_plant(name)
    torch.manual_seed(3)
    actor = make_actor(*plant.policy_bounds(plant.env_config(), None), **plant.network_kwargs())
    with torch.no_grad():  # weights large enough to saturate the hidden units
        for q in actor.parameters():
            q.add_(spread * torch.randn_like(q))
    return plant, actor


def _obs(plant, n: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(5)
    x = plant.physics.sample_outer((n,), g)
    return torch.cat([x, 3 * torch.randn(n, x.shape[-1], generator=g)])  # and far outside


@pytest.mark.parametrize("name", PLANTS)
@pytest.mark.parametrize("spread", [0.0, 0.5, 2.0])
def test_sigmoid_kernel_is_tanh_to_float32_rounding(name, spread):
    """Against the float64 network (the function both compute), the folded kernel's error is
    float32 rounding: at most 4x torch.tanh's (measured 1.3-3.3x in max, 1.5-3.4x in rms)."""
    plant, actor = _actor(name, spread)
    obs = _obs(plant, 20_000)
    with torch.inference_mode():
        exact = deterministic_action(actor, "torch")(obs).double()
        folded = deterministic_action(actor, "sigmoid")(obs).double()
        truth = deterministic_action(copy.deepcopy(actor).double(), "torch")(obs.double())
    err_torch, err_folded = (exact - truth).abs(), (folded - truth).abs()
    assert err_folded.max() <= 4 * err_torch.max() + 1e-7
    assert err_folded.pow(2).mean().sqrt() <= 4 * err_torch.pow(2).mean().sqrt() + 1e-8
    assert not torch.equal(folded, exact)  # a different kernel, not torch.tanh again


@pytest.mark.parametrize("tanh", ["torch", "sigmoid"])
def test_module_and_tensor_path_agree_under_each_kernel(tanh):
    plant, actor = _actor("quadrotor", 0.5)
    policy = DeterministicPolicy(actor, tanh=tanh)
    obs = _obs(plant, 1000)
    with torch.inference_mode():
        module = policy(TensorDict({"observation": obs}, [obs.shape[0]]))["action"]
        assert torch.equal(deterministic_action(policy)(obs), module)
    # new weights (load_state_dict copies in place): the module folds them again
    _, other = _actor("quadrotor", 1.0)
    actor.load_state_dict(other.state_dict())
    with torch.inference_mode():
        module = policy(TensorDict({"observation": obs}, [obs.shape[0]]))["action"]
        assert torch.equal(deterministic_action(other, tanh)(obs), module)
    pickle.loads(pickle.dumps(policy))  # a worker's copy (the cached closure is dropped)
    # under autograd the module is the actor's own (gradients flow through torch.tanh)
    loc = policy(TensorDict({"observation": obs[:4]}, [4]))["action"]
    assert loc.requires_grad


def test_a_bad_kernel_is_refused_by_name(tmp_path):
    policy_file = save_test_policy(tmp_path / "policy.pt", seed=2)
    with pytest.raises(ValueError, match=r"tanh must be one of \['torch', 'sigmoid'\], got 'fast'"):
        load_eval_policy(policy_file, tanh="fast")
    with pytest.raises(ValueError, match="tanh must be one of"):
        DeterministicPolicy(_actor("quadrotor", 0.0)[1], tanh="relu")
    with pytest.raises(ConfigError, match="tanh"):
        compose_settings("sweep", ["tanh=fast"])
    assert compose_settings("sweep", []).tanh == "sigmoid"
