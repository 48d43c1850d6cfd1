"""The planar quadrotor as a :class:`~cascade_rl.plants.CascadePlant` (PD pitch loop + filter)."""

from __future__ import annotations

import torch

from cascade_rl.plants.base import CascadePlant, GainAxis, PlantLabels
from cascade_rl.plants.base import as_decimal as _f32
from cascade_rl.plants.base import as_float64 as _f64
from cascade_rl.plants.quadrotor import physics as quad
from cascade_rl.plants.quadrotor.config import QuadrotorEnvConfig, QuadrotorInnerLoopConfig
from cascade_rl.plants.quadrotor.envs import ReducedQuadrotorEnv, make_closed_loop_env
from cascade_rl.plants.quadrotor.error_dynamics import analytic_alpha_beta
from cascade_rl.safety import lipschitz_tv

__all__ = ["QuadrotorPlant"]


class QuadrotorPlant(CascadePlant):
    """The planar quadrotor of ``docs/spec.md`` §1-§6."""

    name = "quadrotor"
    env_config = QuadrotorEnvConfig
    inner_loop_config = QuadrotorInnerLoopConfig
    gains = (GainAxis("omega_n", r"$\omega_n$ (rad/s)", 0.0, 1000.0, low_open=True),
             GainAxis("zeta", r"$\zeta$", 0.0, 100.0))
    labels = PlantLabels(
        tracking_title=r"mean tracking error $|\theta - \theta^*|$ (rad)", tracking_unit="rad",
        cost_text="1{p_x > 9}",
        saturated_reason="pitch moment saturated (linear certificate does not apply)",
    )
    obs_dim = 4
    reference_index = 1
    control_index = 1
    curriculum_anchor = (8.925, 0.0, 9.0, 0.0)
    wall = (0, 1, 9.0)  # p_x <= 9, velocity v_x
    goal_index = (0, 2)  # (p_x, p_z)
    #: fixed observation scaling of the networks: centre of the arena, typical spread
    obs_loc = (5.0, 0.0, 5.0, 0.0)
    obs_scale = (4.0, 1.5, 4.0, 1.5)

    def _params(self, env: QuadrotorEnvConfig) -> quad.QuadrotorParams:
        return quad.QuadrotorParams(noise_std=env.noise_std)

    def make_reduced_env(self, env, num_envs, *, cost_margin, seed, device="cpu"):
        return ReducedQuadrotorEnv(
            batch_size=[num_envs], device=device, params=self._params(env),
            max_steps=env.max_steps, dF_max=env.dF_max, theta_max=env.theta_max,
            cost_margin=cost_margin, seed=seed,
        )

    def make_closed_loop_env(self, env, inner_loop, batch_size, gains, *, seed, device="cpu"):
        return make_closed_loop_env(
            batch_size, gains["omega_n"], gains["zeta"], device=device,
            params=self._params(env), max_steps=env.max_steps, dF_max=env.dF_max,
            theta_max=env.theta_max, moment_max=inner_loop.moment_max,
            time_constant=inner_loop.time_constant, reset_mode=inner_loop.reset_mode,
            cost_margin=0.0, seed=seed,
        )

    def sample_initial_state(self, shape, generator=None, device=None):
        return quad.sample_initial_state(shape, generator, device)

    def final_distance(self, outer):
        task = quad.QuadrotorTask()
        return torch.hypot(outer[..., 0] - task.goal_x, outer[..., 2] - task.goal_z)

    def action_bounds(self, env):
        return [-env.dF_max, -env.theta_max], [env.dF_max, env.theta_max]

    def control_bounds(self, inner_loop):
        return -float(inner_loop.moment_max), float(inner_loop.moment_max)

    def certificate(self, gains, *, env, inner_loop, margin):
        dt = float(quad.QuadrotorParams().dt)
        return analytic_alpha_beta(_f64(gains["omega_n"]), _f64(gains["zeta"]), dt,
                                   inner_loop.time_constant, margin=margin)

    def initial_error_state(self, td, env, gains):
        # [theta_0 - theta*_0, theta_dot_0, q_0]: the rate and the filter start at zero
        space = env.action_spec.space
        inner = td.get("inner_state")
        ref0 = torch.clamp(td.get("action")[..., 1], space.low[..., 1], space.high[..., 1])
        rate0 = td.get(("next", "reference_rate"))[..., 0]
        return torch.stack([inner[..., 0] - ref0, inner[..., 1], rate0], -1).double()

    def lipschitz(self, env):
        params = quad.QuadrotorParams()
        return lipschitz_tv(env.noise_std, float(params.hover_thrust) + env.dF_max,
                            float(params.dt), float(params.mass))

    def transition_gap(self, td, env):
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

    def settings(self, env, inner_loop):
        params = quad.QuadrotorParams()
        return {
            "dt": _f32(params.dt), "dF_max": float(env.dF_max), "theta_max": float(env.theta_max),
            "F_max": _f32(params.hover_thrust) + float(env.dF_max), "cost_margin": 0.0,
            "time_constant": float(inner_loop.time_constant), "reset_mode": inner_loop.reset_mode,
            "moment_max": float(inner_loop.moment_max),
        }
