"""The planar quadrotor as a :class:`~cascade_rl.plants.CascadePlant` (PD pitch loop + filter)."""

from __future__ import annotations

import torch

from cascade_rl.plants.base import CascadePlant
from cascade_rl.plants.declarations import PlantLabels, PlantTask, SafetyModel
from cascade_rl.plants.quadrotor import physics as quad
from cascade_rl.plants.quadrotor.config import QuadrotorEnvConfig, QuadrotorInnerLoopConfig
from cascade_rl.plants.quadrotor.envs import PHYSICS, make_closed_loop_env
from cascade_rl.plants.quadrotor.error_dynamics import error_dynamics
from cascade_rl.plants.quadrotor.paper_region import paper_region
from cascade_rl.plants.schema import GainAxis
from cascade_rl.plants.schema import as_decimal as _f32
from cascade_rl.plants.schema import as_float64 as _f64
from cascade_rl.safety import lipschitz_tv

__all__ = ["QuadrotorPlant"]


def _final_distance(outer):
    task = quad.QuadrotorTask()
    return torch.hypot(outer[..., 0] - task.goal_x, outer[..., 2] - task.goal_z)


def _error_dynamics(gains, env, inner_loop):
    dt = float(quad.QuadrotorParams().dt)
    return error_dynamics(_f64(gains["omega_n"]), _f64(gains["zeta"]), dt,
                          inner_loop.time_constant)


def _error_state(td, env, gains):
    # [theta_t - theta*_t, theta_dot_t, q_t]: q_t the filter's rate estimate used at step t
    space = env.action_spec.space
    inner = td.get("inner_state")
    ref = torch.clamp(td.get("action")[..., 1], space.low[..., 1], space.high[..., 1])
    rate = td.get(("next", "reference_rate"))[..., 0]
    return torch.stack([inner[..., 0] - ref, inner[..., 1], rate], -1).double()


def _lipschitz(env):
    params = quad.QuadrotorParams()
    return lipschitz_tv(env.noise_std, float(params.hover_thrust) + env.dF_max,
                        float(params.dt), float(params.mass))


def _transition_gap(td, env):
    # the velocity update v_{t+1} = v_t + (F/m) dt [sin p, cos p] - [0, g dt] + sigma w
    # with p = theta_t (full) or theta*_t (reduced); positions follow from v_{t+1}. In the
    # env's dtype (one step's float32 rounding is ~1e-7 m/s, far below any sigma used)
    params = quad.QuadrotorParams()
    m, g, dt = float(params.mass), float(params.gravity), float(params.dt)
    action = td.get("action")
    a = (m * g + action[..., 0].clamp(-env.dF_max, env.dF_max)) * (dt / m)
    ref = action[..., 1].clamp(-env.theta_max, env.theta_max)
    theta = td.get("inner_state")[..., 0]
    sin_t, cos_t = torch.sin(theta), torch.cos(theta)
    gap = torch.stack((a * (sin_t - torch.sin(ref)), a * (cos_t - torch.cos(ref))), -1)
    v, v1 = td.get("outer_state"), td.get(("next", "outer_state"))
    residual = torch.stack((v1[..., 1] - v[..., 1] - a * sin_t,
                            v1[..., 3] - v[..., 3] - a * cos_t + g * dt), -1)
    return gap, residual


class QuadrotorPlant(CascadePlant):
    """The planar quadrotor of ``docs/spec.md`` §1-§6."""

    name = "quadrotor"
    physics = PHYSICS
    env_config = QuadrotorEnvConfig
    inner_loop_config = QuadrotorInnerLoopConfig
    gains = (GainAxis("omega_n", r"$\omega_n$ (rad/s)", 0.0, 1000.0, low_open=True),
             GainAxis("zeta", r"$\zeta$", 0.0, 100.0))
    #: the wall p_x <= 9 (velocity v_x), the goal (p_x, p_z); the networks' observation
    #: scaling: centre of the arena, typical spread
    task = PlantTask(anchor=(8.925, 0.0, 9.0, 0.0), final_distance=_final_distance,
                     wall=(0, 1, 9.0), goal_index=(0, 2), obs_loc=(5.0, 0.0, 5.0, 0.0),
                     obs_scale=(4.0, 1.5, 4.0, 1.5))
    safety = SafetyModel(error_dynamics=_error_dynamics, error_state=_error_state,
                         lipschitz=_lipschitz, transition_gap=_transition_gap,
                         control_bounds=lambda il: (-il.moment_max, il.moment_max))
    labels = PlantLabels(
        tracking_title=r"mean tracking error $|\theta - \theta^*|$ (rad)", tracking_unit="rad",
        cost_text="1{p_x > 9}",
        saturated_reason="pitch moment saturated (linear certificate does not apply)",
    )
    #: the seed table's figures around the paper's region (other plants declare none)
    paper_region = staticmethod(paper_region)

    def params(self, env: QuadrotorEnvConfig) -> quad.QuadrotorParams:
        return quad.QuadrotorParams(noise_std=env.noise_std)

    def make_closed_loop_env(self, env, inner_loop, batch_size, gains, *, seed, device="cpu"):
        return make_closed_loop_env(
            batch_size, gains["omega_n"], gains["zeta"], device=device,
            params=self.params(env), max_steps=env.max_steps, dF_max=env.dF_max,
            theta_max=env.theta_max, moment_max=inner_loop.moment_max,
            time_constant=inner_loop.time_constant, reset_mode=inner_loop.reset_mode,
            cost_margin=0.0, seed=seed,
        )

    def action_bounds(self, env):
        return [-env.dF_max, -env.theta_max], [env.dF_max, env.theta_max]

    def settings(self, env, inner_loop):
        params = quad.QuadrotorParams()
        return {
            "dt": _f32(params.dt), "dF_max": float(env.dF_max), "theta_max": float(env.theta_max),
            "F_max": _f32(params.hover_thrust) + float(env.dF_max), "cost_margin": 0.0,
            "time_constant": float(inner_loop.time_constant), "reset_mode": inner_loop.reset_mode,
            "moment_max": float(inner_loop.moment_max),
        }
