"""Asymmetric bounds: a one-way actuator (``u in [0, u_max]``, ``q* in [0, q_max]``) is flagged as
saturated when its command falls below 0, its analytic certificate is refused there, and its
references are clipped to ``[0, q_max]``, not to ``+-q_max``."""

from __future__ import annotations

import pytest
import torch
from one_way_plant import OneWayTankPlant
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
from cascade_rl.evaluation.rollout import evaluation_initial_states
from cascade_rl.plants import get_plant

PLANT = "one_way_plant.OneWayTankPlant"


def policy(fn):
    return TensorDictModule(fn, in_keys=["observation"], out_keys=["action"])


#: fill at q* = q_max until the level reaches 0.25 m, then ask for no inflow: the PI command
#: undershoots below 0 (the pump cannot run backwards)
STEP_DOWN = policy(lambda h: torch.where(h < 0.25, 1.0, 0.0))
HOLD = policy(lambda h: torch.full_like(h, 0.3))


@pytest.fixture
def tank():
    plant = get_plant(PLANT)
    return plant, plant.env_config(noise_std=0.01), plant.inner_loop_config()


def _row(tank, pol, n=8, noise_std=None):
    plant, env, il = tank
    env = env if noise_std is None else plant.env_config(noise_std=noise_std)
    ics = evaluation_initial_states(plant, n)
    (row,) = evaluate_gain_grid(pol, {"k_p": [il.k_p], "k_i": [il.k_i]}, ics, env=env,
                                inner_loop=il)
    return row, ics


def test_the_plant_declares_one_sided_bounds(tank):
    plant, env, il = tank
    assert isinstance(plant, OneWayTankPlant)
    assert plant.reference_bounds(env) == (0.0, 1.0)
    assert plant.control_bounds(il) == (0.0, 2.0)


def test_saturation_at_the_low_bound_is_flagged_and_refuses_the_certificate(tank):
    plant, env, il = tank
    # the command goes below the low bound 0 but stays above -u_max: a |u| > u_max test misses it
    cl = plant.closed_loop_env(env, il, (8,), {"k_p": torch.tensor(il.k_p),
                                                    "k_i": torch.tensor(il.k_i)}, seed=0)
    ics = evaluation_initial_states(plant, 8)
    td = cl.reset(TensorDict({"outer_state": ics}, [8]))
    u = cl.rollout(env.max_steps, STEP_DOWN, auto_reset=False, tensordict=td)[
        "next", "plant_action"]
    assert -il.u_max < u.min() < 0.0 and u.max() <= il.u_max

    row, _ = _row(tank, STEP_DOWN)
    assert row["control_saturated"] is True
    assert row["alpha"] is not None and row["alpha"] < 1  # the loop contracts: only saturation
    assert row["bound"] is None and row["bound_vacuous"] is True
    assert row["bound_reason"] == plant.labels.saturated_reason

    held, _ = _row(tank, HOLD)
    assert held["control_saturated"] is False
    assert held["bound_reason"] != plant.labels.saturated_reason


def test_references_are_clipped_to_the_low_bound_not_to_minus_high(tank):
    # q* = 0.5 while filling, then -1 (clipped to 0): one increment of 0.5 per filling
    # episode (no noise: the level never falls back below 0.25); a +-q_max clamp gives 1.5
    fill_then_minus_one = policy(lambda h: torch.where(h < 0.25, 0.5, -1.0))
    row, ics = _row(tank, fill_then_minus_one, noise_std=0.0)
    filling = (ics[:, 0] < 0.25).double().mean().item()
    assert 0 < filling < 1
    assert row["D"] == pytest.approx(0.5 * filling, rel=1e-6)
