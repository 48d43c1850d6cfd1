"""``check_plant``: the shipped plants pass; a wrong A/B, an outer update reading the post-step
inner state and a broken spec are each caught, by name and amount."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from one_way_plant import FullTankEnv, OneWayTankPlant

from cascade_rl.envs import INNER_STATE, OUTER_STATE, ClosedLoopEnv
from cascade_rl.plants.check import PlantCheckError, check_plant, main
from cascade_rl.plants.motor_cart import MotorCartPlant
from cascade_rl.plants.motor_cart.physics import error_dynamics
from cascade_rl.safety import lyapunov_certificate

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

    def certificate(self, gains, *, env, inner_loop, margin):
        A, B = error_dynamics(gains["k_p"], gains["k_i"], 0.05, 2 * env.motor_time_constant)
        return lyapunov_certificate(A, B, margin=margin)


def test_a_wrong_error_model_is_caught():
    with pytest.raises(PlantCheckError, match="fails check 'error_dynamics'") as err:
        check_plant(WrongLagCart())
    assert err.value.check == "error_dynamics" and err.value.amount > 1e-2


class PostStepFullTank(FullTankEnv):
    """The outer update reads the post-step inflow (the convention the theorem does not use)."""

    def _transition(self, state, action):
        nxt = super()._transition(state, action)
        return {OUTER_STATE: self._level(state[OUTER_STATE], nxt[INNER_STATE]),
                INNER_STATE: nxt[INNER_STATE]}


class PostStepTank(OneWayTankPlant):
    def make_closed_loop_env(self, env, inner_loop, batch_size, gains, *, seed, device="cpu"):
        cl = super().make_closed_loop_env(env, inner_loop, batch_size, gains, seed=seed,
                                          device=device)
        base = PostStepFullTank(inner_loop.u_max, params=cl.base_env.params,
                                batch_size=cl.batch_size, max_steps=env.max_steps, seed=seed)
        return ClosedLoopEnv(base, cl.inner_loop.clone())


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
