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
from cascade_rl.transforms import PIController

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


def test_an_outer_update_on_the_post_step_inner_state_breaks_the_identity():
    with pytest.raises(PlantCheckError, match="fails check 'cascade_identity'") as err:
        check_plant(PostStepTank())
    assert err.value.amount > 0


class FeedForwardPostStepTank(PostStepTank):
    """The post-step read behind a PI law with reference feed-forward ``u = r + k_p e + k_i z``
    (``c = 1`` for the pump's lag ``b = 1 - a``): from a zero integrator the command is ``r``,
    which keeps ``q = r``, so pre- and post-step inflow agree and a check from the reset's zeros
    passes; from a random integrator they differ."""

    def controller(self, gains, params, inner_loop):
        return PIController(gains["k_p"], gains["k_i"], dt=float(params.dt), tracked_index=[0],
                            feedforward=1.0)


def test_a_post_step_read_behind_a_feed_forward_pi_loop_is_caught():
    with pytest.raises(PlantCheckError, match="fails check 'cascade_identity'") as err:
        check_plant(FeedForwardPostStepTank())
    assert err.value.amount > 0


def test_a_drawn_parameter_reaches_the_physics():
    assert check_plant("quadrotor")["deployment"] == ["mass", "inertia"]
    assert check_plant("motor_cart")["deployment"] == ["mass", "motor_time_constant"]


class IgnoredTauTank(OneWayTankPlant):
    """Declares tau varies=True but the physics reads a constant."""

    physics = replace(PHYSICS, full_step=lambda h, q, u, p, noise=None: (
        level_step(h, q, p, noise), 0.6 * q + 0.4 * u))


def test_a_varying_parameter_the_physics_ignores_is_caught():
    with pytest.raises(PlantCheckError, match="check 'deployment'.*tau.*does not read it"):
        check_plant(IgnoredTauTank(), steps=40, tol=1.0)


class BadSpecTank(OneWayTankPlant):
    def make_reduced_env(self, env, num_envs, *, cost_margin, seed, device="cpu", **kwargs):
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


class RaisingController(OneWayTankPlant):
    def controller(self, gains, params, inner_loop):
        raise RuntimeError("no law today")


class NoneGains(OneWayTankPlant):
    def gain_values(self, inner_loop):
        return None


class WrongShapeState(OneWayTankPlant):
    safety = replace(OneWayTankPlant.safety,
                     error_state=lambda td, env, gains: torch.zeros(3, dtype=torch.float64))


class WrongShapeA(OneWayTankPlant):
    safety = replace(OneWayTankPlant.safety,
                     error_dynamics=lambda g, env, il: (torch.zeros(2, 2), torch.zeros(2)))


class RaisingStep(OneWayTankPlant):
    physics = replace(PHYSICS, full_step=lambda *args: 1 / 0)


@pytest.mark.parametrize("plant, check, text", [
    ("RaisingController", "env_specs", "RuntimeError in controller(): no law today"),
    ("NoneGains", "gains", "gain_values returns None"),
    ("WrongShapeState", "error_dynamics", "safety.error_state returns shape (3,), expected"),
    ("WrongShapeA", "error_dynamics", "A of shape (2, 2)"),
    ("RaisingStep", "env_specs", "ZeroDivisionError in physics.full_step"),
])
def test_any_exception_of_the_plant_is_one_named_line(plant, check, text, capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    assert main([f"test_plant_check.{plant}"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"fails check {check!r}" in err and text in err, err


@pytest.mark.parametrize("source, text", [
    ("def broken(:\n", "SyntaxError at import"),
    ("raise RuntimeError('no config at import')\n", "RuntimeError at import (no config"),
])
def test_a_module_that_does_not_import_is_one_named_line(source, text, tmp_path, capsys,
                                                         monkeypatch):
    (tmp_path / "bad_plant_mod.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert main(["bad_plant_mod.Plant"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "cannot import plant 'bad_plant_mod.Plant'" in err and text in err
