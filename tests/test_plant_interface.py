"""The plant interface: what a plant declares, what is derived from it, and the named errors for
what is missing (cascade_rl/plants/base.py, registry.py; the config's plant selection)."""

from __future__ import annotations

import sys
import types

import pytest
import torch
from one_way_plant import PHYSICS, OneWayTankPlant

from cascade_rl.config import ConfigError
from cascade_rl.config.settings import compose_settings
from cascade_rl.envs import ReducedEnv
from cascade_rl.plants import CascadePlant, get_plant
from cascade_rl.plants.base import MIGRATION
from cascade_rl.training.building import shaping_transforms

TANK = "one_way_plant.OneWayTankPlant"


def test_what_the_envs_know_is_derived_from_the_physics():
    plant = get_plant(TANK)
    env = plant.env_config()
    assert plant.physics.outer_dim == PHYSICS.outer_dim == 1
    assert (plant.physics.reference_index, plant.physics.control_index) == (0, 0)
    red = plant.make_reduced_env(env, 3, cost_margin=0.0, seed=0)
    assert isinstance(red, ReducedEnv) and red.batch_size == (3,)
    assert red.action_spec.space.low.tolist() == [[0.0]] * 3  # one-sided, from action_bounds
    gen = torch.Generator().manual_seed(1)
    want = PHYSICS.sample_outer((5,), torch.Generator().manual_seed(1))
    assert torch.equal(plant.physics.sample_outer((5,), gen), want)
    spec = plant.reduced_action_spec(env, (2, 4))
    assert spec.shape == (2, 4, 1) and spec.space.high.unique().tolist() == [1.0]
    # no observation scaling declared: none (not the networks' default, the quadrotor's)
    assert plant.network_kwargs() == {"obs_dim": 1, "obs_loc": [0.0], "obs_scale": [1.0]}


def test_every_missing_piece_is_named_at_once(monkeypatch):
    class HalfPlant(CascadePlant):  # a name and physics, a task of the wrong kind, nothing else
        name = "half"
        physics = PHYSICS
        task = {"anchor": (0.5,)}

    module = types.ModuleType("half_plant")
    module.HalfPlant = HalfPlant
    monkeypatch.setitem(sys.modules, "half_plant", module)
    with pytest.raises(ValueError) as err:
        get_plant("half_plant.HalfPlant")
    msg = str(err.value)
    for piece in ("env_config", "inner_loop_config", "gains", "labels", "task", "safety",
                  "action", "control", "controller()"):
        assert piece in msg, piece
    assert "physics" not in msg.split("declare")[1]
    assert "task (a PlantTask, got dict)" in msg


def test_a_plant_of_the_previous_interface_gets_what_replaces_each_old_member(monkeypatch):
    class OldPlant(CascadePlant):  # the previous interface: four methods, no action/control
        name, physics = "old", PHYSICS

        def params(self, env):
            return None

        def action_bounds(self, env):
            return [-1.0], [1.0]

        def make_closed_loop_env(self, env, inner_loop, batch_size, gains, *, seed, device="cpu"):
            return None

        def settings(self, env, inner_loop):
            return {}

    module = types.ModuleType("old_plant")
    module.OldPlant = OldPlant
    monkeypatch.setitem(sys.modules, "old_plant", module)
    with pytest.raises(ValueError) as err:
        get_plant("old_plant.OldPlant")
    msg = str(err.value)
    for member in ("make_closed_loop_env", "params", "action_bounds", "settings"):
        assert MIGRATION[member] in msg, member
    assert "controller()" in msg and "action" in msg and "control" in msg


def test_shaping_follows_from_what_the_plant_declares():
    cfg = compose_settings("train", ["shaping.lookahead=1.0", "shaping.goal_coeff=0.5"])
    quad = get_plant("quadrotor")
    assert len(shaping_transforms(cfg, quad, list(quad.task.anchor))) == 2
    tank = OneWayTankPlant()  # no wall, no goal entries: no look-ahead cost, no goal pull
    assert tank.task.wall is None and tank.task.goal_index is None
    assert shaping_transforms(cfg, tank, [0.5]) == []


def test_env_plant_without_its_group_file_names_the_group_not_the_other_plants_keys():
    with pytest.raises(ConfigError) as err:
        compose_settings("train", ["env.plant=motor_cart"])
    msg = str(err.value)
    assert "unknown config key" not in msg
    assert "env.plant='motor_cart'" in msg and "group" in msg and "env=<file>" in msg
    assert "['dF_max', 'theta_max']" in msg  # what it still holds, and where it came from
    # a genuine typo under the plant's own group still names the key
    with pytest.raises(ConfigError, match="unknown config key env.force_mx"):
        compose_settings("train", ["env=motor_cart", "+env.force_mx=1.0"])


@pytest.mark.parametrize("goal_index", [None, (0,)])
def test_the_in_goal_part_of_trained_follows_from_the_goal_entries(goal_index, tmp_path,
                                                                   monkeypatch):
    from one_way_plant import TankEnvConfig
    from policy_helpers import small_train_cfg

    from cascade_rl.plants import PlantTask
    from cascade_rl.training.trainer import PPOLagrangianTrainer

    # a tank that declares the goal entries, or not; an unreachable in-goal fraction and a
    # distance criterion every policy meets, so "trained" is the in-goal part alone
    monkeypatch.setattr(OneWayTankPlant, "task", PlantTask(
        anchor=(0.5,), final_distance=OneWayTankPlant.task.final_distance,
        goal_index=goal_index))
    cfg = small_train_cfg(**{"eval.min_in_goal": 1.0, "eval.goal_distance": 100.0,
                             "eval.goal_radius": 1e-9, "eval.num_initial_states": 8,
                             "shaping.lookahead": 0.0, "shaping.goal_coeff": 0.0,
                             "lagrangian.delta": 0.99})
    cfg.env = TankEnvConfig(num_envs=4, max_steps=20)
    cfg.actor.output_bound = cfg.actor.output_low = None
    m = PPOLagrangianTrainer(cfg, tmp_path).evaluate()
    assert m["eval/in_goal"] == 0.0  # no episode ends within 1e-9 of the goal
    assert m["eval/trained"] == (1.0 if goal_index is None else 0.0)
