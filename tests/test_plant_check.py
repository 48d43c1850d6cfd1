"""``check_plant``: the shipped plants pass; a wrong A/B, an outer update reading the post-step
inner state and a broken spec are each caught, by name and amount."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch
from one_way_plant import PHYSICS, OneWayTankPlant, level_step

from cascade_rl.envs import OUTER_STATE
from cascade_rl.plants.check import PlantCheckError, check_plant, main
from cascade_rl.plants.motor_cart import MotorCartPlant
from cascade_rl.plants.motor_cart.physics import error_dynamics

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("plant", ["quadrotor", "motor_cart", "one_way_plant.OneWayTankPlant",
                                   "dc_motor_plant.DCMotorPlant"])
def test_shipped_plants_pass(plant, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "dc_motor"))
    figures = check_plant(plant)
    assert figures["cascade_identity"] == 0.0
    assert figures["error_dynamics"] <= 1e-6  # float32 rounding, far below the 1e-4 tolerance
    assert figures["checked_steps"] > 100


class WrongLagCart(MotorCartPlant):
    """Declares error dynamics for a motor lag twice the real one."""

    safety = replace(MotorCartPlant.safety, error_dynamics=lambda gains, env, il: error_dynamics(
        gains["k_p"], gains["k_i"], 0.05, 2 * env.motor_time_constant))


def test_a_wrong_error_model_is_caught():
    with pytest.raises(PlantCheckError, match="fails check 'error_dynamics'") as err:
        check_plant(WrongLagCart())
    assert err.value.check == "error_dynamics" and err.value.amount > 1e-2


def post_step(h, q, u, p, noise=None):
    """The outer update on the post-step inflow (the convention the theorem does not use)."""
    _, q_next = PHYSICS.full_step(h, q, u, p, noise)
    return level_step(h, q_next, p, noise), q_next


class PostStepTank(OneWayTankPlant):
    physics = replace(PHYSICS, full_step=post_step)

    def full_env(self, env, inner_loop, batch_size, seed, device="cpu"):
        base = super().full_env(env, inner_loop, batch_size, seed, device)
        base.physics = self.physics
        return base


def test_an_outer_update_on_the_post_step_inner_state_breaks_the_identity():
    with pytest.raises(PlantCheckError, match="fails check 'cascade_identity'") as err:
        check_plant(PostStepTank())
    assert err.value.amount > 0


class BadSpecTank(OneWayTankPlant):
    def make_reduced_env(self, env, num_envs, *, cost_margin, seed, device="cpu"):
        red = super().make_reduced_env(env, num_envs, cost_margin=cost_margin, seed=seed)
        red._observe = lambda state: torch.cat([state[OUTER_STATE]] * 2, -1)  # 2 != obs_dim 1
        return red


def test_a_spec_the_env_does_not_keep_is_caught():
    with pytest.raises(PlantCheckError, match="check 'env_specs': check_env_specs on the "
                                              "reduced env"):
        check_plant(BadSpecTank())


def test_the_command_line(capsys):
    assert main(["motor_cart"]) == 0
    assert "plant motor_cart passes: cascade_identity 0" in capsys.readouterr().out
    assert main(["no_such_plant"]) == 1
    assert "unknown plant 'no_such_plant'" in capsys.readouterr().err
