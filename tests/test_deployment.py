"""Parameter declarations (``param``), the deployed plant (``Deployment``) and per-env params in
every env (``docs/new_plant.md``, "Parameters" and "Deployment")."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from cascade_rl.plants.deployment import Deployment
from cascade_rl.plants.motor_cart.physics import MotorCartParams
from cascade_rl.plants.quadrotor import FullQuadrotorEnv, ReducedQuadrotorEnv
from cascade_rl.plants.quadrotor.physics import QuadrotorParams


def test_declarations_give_ranges_and_what_varies():
    specs = QuadrotorParams.declared()
    assert [n for n, s in specs.items() if s.varies] == ["mass", "inertia", "noise_std"]
    assert specs["mass"].unit == "kg" and specs["mass"].range_text == "> 0"
    assert specs["noise_std"].range_text == ">= 0"
    assert not specs["dt"].varies and not specs["gravity"].varies
    assert MotorCartParams.declared()["motor_time_constant"].varies


@pytest.mark.parametrize("name, value, text", [
    ("mass", 0.0, "mass must be finite and > 0 kg, got 0.0"),
    ("inertia", float("nan"), "inertia must be finite and > 0 kg m^2, got nan"),
    ("noise_std", -0.1, "noise_std must be finite and >= 0 m/s per step, got -0.1"),
    ("mass", torch.tensor([1.0, -2.0]), "mass must be finite and > 0 kg, got -2.0"),
])
def test_validation_from_the_declaration(name, value, text):
    with pytest.raises(ValueError, match=text.replace("^", r"\^")):
        QuadrotorParams(**{name: value})


def test_replace_validates_and_names_unknown_fields():
    p = QuadrotorParams().replace(mass=1.2)
    assert float(p.mass) == pytest.approx(1.2) and float(p.inertia) == pytest.approx(0.02)
    with pytest.raises(ValueError, match="has no parameter 'masss'"):
        QuadrotorParams().replace(masss=1.0)
    with pytest.raises(ValueError, match="mass must be finite and > 0"):
        QuadrotorParams().replace(mass=-1.0)


def test_deployment_validates_and_names_loop_changes():
    assert Deployment().is_nominal and not Deployment().changes_loop
    assert Deployment(measurement_delay=torch.tensor([0, 2])).loop_changes() == (
        "measurement_delay",)
    assert Deployment(measurement_noise=0.01).changes_loop
    heavy = Deployment(params=QuadrotorParams(mass=torch.tensor([1.0, 1.2])))
    assert heavy.drawn() == ("mass",) and heavy.loop_changes() == ("params.mass",)
    # the nominal values themselves, given per env, change nothing
    assert not Deployment(params=QuadrotorParams(mass=torch.ones(3))).changes_loop
    for kwargs, text in [({"actuator_lag": -0.1}, "actuator_lag must be finite and >= 0"),
                         ({"measurement_noise": float("inf")}, "measurement_noise must be"),
                         ({"measurement_delay": 1.5}, "whole number of steps, got 1.5"),
                         ({"measurement_delay": -1}, "must be >= 0 steps, got -1"),
                         ({"measurement_delay": "1"}, "whole number of steps"),
                         ({"params": {"mass": 1.0}}, "must be a PlantParams")]:
        with pytest.raises(ValueError, match=text):
            Deployment(**kwargs)
    assert Deployment(measurement_delay=torch.tensor([1.0, 2.0])).measurement_delay.dtype == \
        torch.int64


def test_per_env_masses_reach_the_full_env_thrust_bounds():
    mass = torch.tensor([0.8, 1.0, 1.2])
    env = FullQuadrotorEnv(batch_size=[3], params=QuadrotorParams(mass=mass), seed=0)
    check_env_specs(env)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    hover = (mass * torch.tensor(9.81)).unsqueeze(-1)
    assert torch.equal(low[:, :1], hover - 5.0) and torch.equal(high[:, :1], hover + 5.0)
    assert torch.equal(high[:, 1], torch.full((3,), 10.0))
    # the env clips each row to its own bounds
    td = env.reset().set("action", torch.tensor([[20.0, 0.0]]).expand(3, 2).clone())
    applied = env.step(td)["next", "outer_state"]
    single = [FullQuadrotorEnv(batch_size=[1], params=QuadrotorParams(mass=float(m)), seed=0)
              for m in mass]
    for b, e in enumerate(single):
        t = e.reset().set("outer_state", td["outer_state"][b:b + 1])
        t = t.set("action", torch.tensor([[20.0, 0.0]]))
        assert torch.equal(e.step(t)["next", "outer_state"][0], applied[b])
    # the nominal scalar path is unchanged
    nominal = FullQuadrotorEnv(batch_size=[2], seed=0).action_spec.space
    assert torch.equal(nominal.low[0], torch.tensor([float(torch.tensor(9.81)) - 5.0, -10.0]))
    ones = FullQuadrotorEnv(batch_size=[2], params=QuadrotorParams(mass=torch.ones(2)), seed=0)
    assert torch.equal(ones.action_spec.space.low, nominal.low)
    assert torch.equal(ones.action_spec.space.high, nominal.high)


def test_per_env_masses_reach_the_reduced_env():
    env = ReducedQuadrotorEnv(batch_size=[2], params=QuadrotorParams(mass=torch.tensor(
        [1.0, 2.0])), seed=0)
    td = env.reset()
    td["outer_state"] = torch.zeros(2, 4)
    out = env.step(td.set("action", torch.tensor([[1.0, 0.0], [1.0, 0.0]])))
    vz = out["next", "outer_state"][:, 3]
    assert vz[0] == pytest.approx(1.0 * 0.05) and vz[1] == pytest.approx(0.5 * 0.05)


def test_a_param_sampler_redraws_the_rows_being_reset():
    def sampler(shape, gen):  # mass ~ U(0.8, 1.2) per env
        return QuadrotorParams(mass=0.8 + 0.4 * torch.rand(shape, generator=gen))

    env = ReducedQuadrotorEnv(batch_size=[4], param_sampler=sampler, seed=0)
    env.reset()
    first = env.params.mass.clone()
    assert first.shape == (4,) and bool(((first >= 0.8) & (first <= 1.2)).all())
    td = env.reset()
    td["_reset"] = torch.tensor([[True], [False], [True], [False]])
    second = env.params.mass.clone()
    env.reset(td)
    third = env.params.mass
    assert torch.equal(third[[1, 3]], second[[1, 3]]) and not torch.equal(third[[0, 2]],
                                                                         second[[0, 2]])
    again = ReducedQuadrotorEnv(batch_size=[4], param_sampler=sampler, seed=0)
    again.reset()
    assert torch.equal(again.params.mass, first)  # from the env's seeded generator
    with pytest.raises(ValueError, match="param_sampler returned dict"):
        ReducedQuadrotorEnv(batch_size=[2], param_sampler=lambda s, g: {"mass": 1.0}).reset()
