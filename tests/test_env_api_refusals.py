"""The env API refuses, with one named ValueError, what it would otherwise take silently or
crash on: gains that are neither a number nor a tensor, complex gains and states,
devices this machine cannot run."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from cascade_rl.plants import get_plant
from cascade_rl.plants.motor_cart import make_closed_loop_env as cart_closed_loop
from cascade_rl.plants.quadrotor import (
    FullQuadrotorEnv,
    QuadrotorParams,
    ReducedQuadrotorEnv,
    make_closed_loop_env,
)


@pytest.mark.parametrize("make, name, value, text", [
    (lambda v: make_closed_loop_env(2, omega_n=v, seed=0), "omega_n", [6.0], "list [6.0]"),
    (lambda v: make_closed_loop_env(2, zeta=v, seed=0), "zeta", (0.7,), "tuple (0.7,)"),
    (lambda v: make_closed_loop_env(2, omega_n=v, seed=0), "omega_n", 6 + 1j, "complex"),
    (lambda v: make_closed_loop_env(2, omega_n=v, seed=0), "omega_n",
     torch.tensor([6.0, 7.0], dtype=torch.complex64), "must be real"),
    (lambda v: cart_closed_loop(2, k_p=v, seed=0), "k_p", [1.0, 2.0], "list"),
    (lambda v: QuadrotorParams(mass=v), "mass", [1.0], "list"),
])
def test_gains_and_params_must_be_real_numbers_or_tensors(make, name, value, text):
    with pytest.raises(ValueError, match=name) as err:
        make(value)
    assert text in str(err.value)


@pytest.mark.parametrize("value, text", [([7.0, 8.0], "list"), (3 + 0j, "complex"),
                                         (torch.ones(2, dtype=torch.complex64), "real")])
def test_set_gains_refuses_lists_and_complex_values(value, text):
    env = make_closed_loop_env(2, seed=0)
    with pytest.raises(ValueError, match="omega_n") as err:
        env.set_gains(omega_n=value)
    assert text in str(err.value)
    assert torch.equal(env.gains["omega_n"], torch.tensor(6.0))  # unchanged


@pytest.mark.parametrize("make", [lambda: ReducedQuadrotorEnv(batch_size=[2], seed=0),
                                  lambda: make_closed_loop_env(2, seed=0)])
def test_a_complex_outer_state_is_refused(make):
    env = make()
    given = TensorDict({"outer_state": torch.zeros(2, 4, dtype=torch.complex64)}, [2])
    with pytest.raises(ValueError, match="initial 'outer_state' must be a real tensor"):
        env.reset(given)
    td = env.reset()
    td["outer_state"] = td["outer_state"].to(torch.complex64)
    with pytest.raises(ValueError, match="state 'outer_state' must be real"):
        env.step(td.set("action", torch.zeros(2, 2)))


@pytest.mark.parametrize("device, text", [("meta", "a meta tensor holds no data"),
                                          ("cuda:7", "CUDA device"),
                                          ("nonsense", "not a device name")])
def test_an_unusable_device_is_refused_by_name(device, text):
    if device == "cuda:7" and torch.cuda.device_count() > 7:
        pytest.skip("this machine has a cuda:7")
    for make in (lambda: ReducedQuadrotorEnv(batch_size=[1], device=device),
                 lambda: FullQuadrotorEnv(batch_size=[1], device=device),
                 lambda: make_closed_loop_env(1, device=device, seed=0),
                 lambda: get_plant("motor_cart").make_reduced_env(
                     get_plant("motor_cart").env_config(), 1, cost_margin=0.0, seed=0,
                     device=device)):
        with pytest.raises(ValueError, match=f"device {device!r}") as err:
            make()
        assert text in str(err.value)
