"""A one-way actuator plant for the tests, built with cascade_rl's public plant API only.

A tank filled by a pump that cannot run backwards: outer state the level ``h`` (m), inner state
the inflow ``q`` (m/s of level), which lags the pump command ``u`` with a first-order time
constant; the reduced model's action is the inflow reference ``q* in [0, q_max]`` and the pump
command is ``u in [0, u_max]``::

    h_{t+1} = h_t + dt q_t            q_{t+1} = a q_t + (1 - a) u_t,   a = exp(-dt / tau)

The outer update reads the pre-step inflow ``q_t`` (the reduced model passes ``q*_t``). The
inner loop is the stock PI law (``u = k_p (q* - q) + k_i z``), whose exact error dynamics are the
motor cart's (:func:`cascade_rl.plants.motor_cart.physics.error_dynamics`: the same first-order
lag). Selected as ``env.plant=one_way_plant.OneWayTankPlant`` (``tests/`` on ``sys.path``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from cascade_rl.envs import CascadePhysics
from cascade_rl.plants import (
    Bounds,
    CascadePlant,
    EnvConfig,
    GainAxis,
    InnerLoopConfig,
    PlantLabels,
    PlantParams,
    PlantTask,
    SafetyModel,
    param,
)
from cascade_rl.plants.motor_cart.physics import error_dynamics
from cascade_rl.plants.pi_loop import pi_error_state
from cascade_rl.safety import lipschitz_tv
from cascade_rl.transforms import PIController

H_GOAL, H_MAX = 0.5, 0.8


@dataclass
class TankParams(PlantParams):
    """``dt`` (s), pump lag ``tau`` (s), level noise (m per step)."""

    dt: float | torch.Tensor = param(0.05, unit="s", certificate=True)
    tau: float | torch.Tensor = param(0.1, unit="s", varies=True, certificate=True)
    noise_std: float | torch.Tensor = param(0.0, unit="m per step", low_open=False,
                                            varies=True, certificate=True)


def level_step(h, q, p: TankParams, noise=None):
    """``h' = h + dt q`` (+ noise): the pre-step inflow (the reduced model passes ``q*``)."""
    nxt = h + p.dt * q
    return nxt if noise is None else nxt + p.noise_std * noise


def full_step(h, q, u, p: TankParams, noise=None):
    a = torch.exp(-p.dt / p.tau)
    return level_step(h, q, p, noise), a * q + (1 - a) * u


def reward_cost(h, task, margin):
    return -((h - H_GOAL) ** 2), (h > H_MAX - margin).to(h.dtype)


def sample_level(shape, generator=None, device=None):
    return 0.3 * torch.rand((*tuple(shape), 1), generator=generator, device=device)


PHYSICS = CascadePhysics(outer_dim=1, inner_dim=1, reduced_step=level_step, full_step=full_step,
                         sample_outer=sample_level, reward_cost=reward_cost, params=TankParams)


@dataclass
class TankEnvConfig(EnvConfig):
    plant: str = "one_way_plant.OneWayTankPlant"
    max_steps: int = 40
    q_max: float = 1.0


@dataclass
class TankInnerLoopConfig(InnerLoopConfig):
    k_p: float = 1.5
    k_i: float = 4.0
    u_max: float = 2.0


def _error_dynamics(gains, env, inner_loop):
    p = TankParams()  # the pump lag is the cart's first-order lag: the same PI error model
    return error_dynamics(gains["k_p"], gains["k_i"], float(p.dt), float(p.tau))


class OneWayTankPlant(CascadePlant):
    """The tank: level outer loop, PI inflow loop, a pump with ``u in [0, u_max]``."""

    name = "one_way_tank"
    physics = PHYSICS
    env_config = TankEnvConfig
    inner_loop_config = TankInnerLoopConfig
    gains = (GainAxis("k_p", r"$k_p$"), GainAxis("k_i", r"$k_i$ (1/s)"))
    action = Bounds(("q_max",), low=(0.0,))  # q* in [0, q_max]
    control = Bounds(("u_max",), low=(0.0,))  # the pump: u in [0, u_max]
    task = PlantTask(anchor=(H_GOAL,), final_distance=lambda h: (h[..., 0] - H_GOAL).abs())
    safety = SafetyModel(
        error_dynamics=_error_dynamics, error_state=pi_error_state,
        lipschitz=lambda env: lipschitz_tv(env.noise_std, 1.0, float(TankParams().dt), 1.0))
    labels = PlantLabels(tracking_title=r"mean tracking error $|q - q^*|$ (m/s)",
                         tracking_unit="m/s", cost_text="1{h > 0.8}",
                         saturated_reason="pump command saturated (linear certificate does "
                                          "not apply)")

    def controller(self, gains, params, inner_loop):
        return PIController(gains["k_p"], gains["k_i"], dt=float(params.dt), tracked_index=[0])
