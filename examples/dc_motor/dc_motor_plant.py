"""A DC motor as a cascade plant, written outside cascade_rl against its public API only.

Outer: the speed ``w`` (rad/s); inner: the current ``i`` (A), commanded as ``i*``; input: the
voltage ``V``. ``J w_dot = K_t i - b w``, ``L i_dot = V - R i - K_e w``, explicit Euler; the
speed update reads the pre-step current. PI current loop with back-EMF feed-forward,
``V = K_e w + k_p e + k_i q``. Task: reach 10 rad/s, never above 12 (``docs/new_plant.md``).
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
    bounded,
    param,
)
from cascade_rl.plants.pi_loop import pi_error_dynamics, pi_error_state
from cascade_rl.safety import lipschitz_tv
from cascade_rl.transforms import PIController

W_GOAL, W_MAX = 10.0, 12.0


@dataclass
class MotorParams(PlantParams):
    """SI units; each field a float or a tensor broadcastable to the batch."""

    inertia: float | torch.Tensor = param(0.01, unit="kg m^2", varies=True, certificate=True)
    friction: float | torch.Tensor = param(0.001, unit="N m s", varies=True)
    torque_constant: float | torch.Tensor = param(0.05, unit="N m/A", varies=True,
                                                  certificate=True)
    emf_constant: float | torch.Tensor = param(0.05, unit="V s/rad", varies=True,
                                               certificate=True)
    resistance: float | torch.Tensor = param(1.0, unit="ohm", varies=True, certificate=True)
    inductance: float | torch.Tensor = param(0.5, unit="H", varies=True, certificate=True)
    dt: float | torch.Tensor = param(0.05, unit="s", certificate=True)
    noise_std: float | torch.Tensor = param(0.0, unit="rad/s per step", low_open=False,
                                            varies=True, certificate=True)


def outer_step(w, i, p: MotorParams, noise=None):
    """``w' = w + dt (K_t i - b w) / J`` (+ noise); ``[*B, 1]`` each."""
    nxt = w + p.dt * (p.torque_constant * i - p.friction * w) / p.inertia
    return nxt if noise is None else nxt + p.noise_std * noise


def full_step(w, i, v, p: MotorParams, noise=None):
    """The speed from the pre-step current, then ``i' = i + dt (V - R i - K_e w) / L``."""
    di = p.dt * (v - p.resistance * i - p.emf_constant * w) / p.inductance
    return outer_step(w, i, p, noise), i + di


def reward_cost(w, task, margin):
    """``-(w - 10)^2 / 100 + 10 * 1{|w - 10| < 0.5}`` and ``1{w > 12 - margin}``."""
    err = w - W_GOAL
    bonus = 10.0 * (err.abs() < 0.5).to(w.dtype)
    return -(err**2) / 100.0 + bonus, (w > W_MAX - margin).to(w.dtype)


def sample_outer(shape, generator=None, device=None):
    return 5.0 * torch.rand((*tuple(shape), 1), generator=generator, device=device)


PHYSICS = CascadePhysics(outer_dim=1, inner_dim=1, reduced_step=outer_step, full_step=full_step,
                         sample_outer=sample_outer, reward_cost=reward_cost, params=MotorParams)


class BackEMFPIController(PIController):
    """:class:`~cascade_rl.transforms.PIController` plus ``K_e w`` (``"outer_state"``)."""

    inputs = ("outer_state",)

    def __init__(self, k_p, k_i, *, dt, emf_constant):
        super().__init__(k_p, k_i, dt=dt, tracked_index=[0])
        self.emf_constant = float(emf_constant)

    def forward(self, reference, inner_state, q_prev, outer_state):
        u, q = super().forward(reference, inner_state, q_prev)
        return u + self.emf_constant * outer_state, q


@dataclass
class DCMotorEnvConfig(EnvConfig):
    """``env`` of ``conf/env/dc_motor.yaml``; ``cost_margin`` in rad/s, ``current_max`` in A."""

    plant: str = "dc_motor_plant.DCMotorPlant"
    max_steps: int = 100
    cost_margin: float = bounded(0.0, 0, W_MAX)
    current_max: float = bounded(2.0, 0, 100, lo_open=True)


@dataclass
class DCMotorInnerLoopConfig(InnerLoopConfig):
    """``inner_loop``: PI current gains (V/A, V/(A s)) and the voltage limit (V)."""

    k_p: float = 5.0
    k_i: float = 20.0
    voltage_max: float = bounded(24.0, 0, 1e38, lo_open=True)


DT, R, L, K_T, J = (float(getattr(MotorParams(), k)) for k in  # float32, as the envs step
                    ("dt", "resistance", "inductance", "torque_constant", "inertia"))


class DCMotorPlant(CascadePlant):
    """The DC motor: speed outer loop, PI current inner loop."""

    name = "dc_motor"
    physics = PHYSICS
    env_config = DCMotorEnvConfig
    inner_loop_config = DCMotorInnerLoopConfig
    gains = (GainAxis("k_p", r"$k_p$ (V/A)", 0.0, 1000.0),
             GainAxis("k_i", r"$k_i$ (V/(A s))", 0.0, 10000.0))
    action = Bounds(("current_max",))  # |i*| <= current_max
    control = Bounds(("voltage_max",))  # |V| <= voltage_max
    #: no wall and no goal entries: no look-ahead cost, goal pull or in-goal criterion
    task = PlantTask(anchor=(W_GOAL,), final_distance=lambda w: (w[..., 0] - W_GOAL).abs(),
                     obs_loc=(5.0,), obs_scale=(5.0,))
    #: the current loop i' = (1 - dt R / L) i + (dt / L) V' (V' past the feed-forward); error
    #: state [i_t - i*_t, k_i q_{t-1} - R i*_t] ("controller_state" holds q_{t-1});
    #: L = K_t dt / (J sigma sqrt(2 pi)) per A: the current enters w' with dt K_t / J
    safety = SafetyModel(error_dynamics=lambda g, env, il: pi_error_dynamics(
                             g["k_p"], g["k_i"], DT, 1.0 - DT * R / L, DT / L, R),
                         lipschitz=lambda env: lipschitz_tv(env.noise_std, K_T, DT, J),
                         error_state=lambda td, env, gains: pi_error_state(td, env, gains, R))
    labels = PlantLabels(tracking_title=r"mean tracking error $|i - i^*|$ (A)", tracking_unit="A",
                         cost_text="1{w > 12 rad/s}",
                         saturated_reason="voltage saturated (linear certificate does not apply)")

    def controller(self, gains, params, inner_loop):
        return BackEMFPIController(gains["k_p"], gains["k_i"], dt=float(params.dt),
                                   emf_constant=float(params.emf_constant))
