"""The motor-driven cart as a :class:`~cascade_rl.plants.CascadePlant` (PI force loop)."""

from __future__ import annotations

import torch

from cascade_rl.plants.base import CascadePlant, GainAxis, PlantLabels
from cascade_rl.plants.base import as_decimal as _f32
from cascade_rl.plants.base import as_float64 as _f64
from cascade_rl.plants.motor_cart import physics as cart
from cascade_rl.plants.motor_cart.config import MotorCartEnvConfig, MotorCartInnerLoopConfig
from cascade_rl.plants.motor_cart.envs import ReducedMotorCartEnv, make_closed_loop_env
from cascade_rl.safety import lipschitz_tv, lyapunov_certificate

__all__ = ["MotorCartPlant"]


class MotorCartPlant(CascadePlant):
    """The motor-driven cart of ``docs/motor_cart.md`` (PI force loop, no rate filter)."""

    name = "motor_cart"
    env_config = MotorCartEnvConfig
    inner_loop_config = MotorCartInnerLoopConfig
    gains = (GainAxis("k_p", r"$k_p$", 0.0, 1000.0), GainAxis("k_i", r"$k_i$ (1/s)", 0.0, 10000.0))
    labels = PlantLabels(
        tracking_title=r"mean tracking error $|f - f^*|$ (N)", tracking_unit="N",
        cost_text="1{x > 1}",
        saturated_reason="motor command saturated (linear certificate does not apply)",
    )
    obs_dim = 2
    reference_index = 0
    control_index = 0
    #: start at the goal with no speed (the goal ball [0.7, 0.9] m is inside the safe set)
    curriculum_anchor = (0.8, 0.0)
    wall = (0, 1, 1.0)  # x <= 1, velocity v
    goal_index = (0,)
    #: fixed observation scaling of the networks: centre and spread of the track
    obs_loc = (-0.5, 0.0)
    obs_scale = (1.0, 1.0)

    def _params(self, env) -> cart.MotorCartParams:
        return cart.MotorCartParams(noise_std=env.noise_std,
                                    motor_time_constant=env.motor_time_constant)

    def make_reduced_env(self, env, num_envs, *, cost_margin, seed, device="cpu"):
        return ReducedMotorCartEnv(batch_size=[num_envs], device=device,
                                   params=self._params(env), max_steps=env.max_steps,
                                   force_max=env.force_max, cost_margin=cost_margin, seed=seed)

    def make_closed_loop_env(self, env, inner_loop, batch_size, gains, *, seed, device="cpu"):
        return make_closed_loop_env(
            batch_size, gains["k_p"], gains["k_i"], device=device, params=self._params(env),
            max_steps=env.max_steps, force_max=env.force_max,
            command_max=inner_loop.command_max, cost_margin=0.0, seed=seed,
        )

    def sample_initial_state(self, shape, generator=None, device=None):
        return cart.sample_initial_state(shape, generator, device)

    def final_distance(self, outer):
        return (outer[..., 0] - cart.MotorCartTask().goal_x).abs()

    def action_bounds(self, env):
        return [-float(env.force_max)], [float(env.force_max)]

    def control_bounds(self, inner_loop):
        return -float(inner_loop.command_max), float(inner_loop.command_max)

    def certificate(self, gains, *, env, inner_loop, margin):
        params = self._params(env)
        A, B = cart.error_dynamics(_f64(gains["k_p"]), _f64(gains["k_i"]), float(params.dt),
                                   float(params.motor_time_constant))
        return lyapunov_certificate(A, B, margin=margin)

    def initial_error_state(self, td, env, gains):
        # [f_0 - f*_0, k_i q_{-1} - f*_0] (N): the force and the integrator start at zero
        space = env.action_spec.space
        ref0 = torch.clamp(td.get("action")[..., 0], space.low[..., 0], space.high[..., 0])
        if gains is None:  # the gains of the env's own PI loop, [*B] or scalar
            k_i = env.inner_loop.gains["k_i"].to(ref0.dtype)
        else:  # [G] for a [G, N] batch
            k_i = torch.as_tensor(gains["k_i"], dtype=ref0.dtype, device=ref0.device)
            k_i = k_i.reshape(*k_i.shape, *([1] * (ref0.ndim - k_i.ndim)))
        q_prev = td.get("controller_state")[..., 0]
        force = td.get("inner_state")[..., 0]
        return torch.stack([force - ref0, k_i * q_prev - ref0], -1).double()

    def lipschitz(self, env):
        # the force enters v_{t+1} = v_t + (f/m) dt + w: the mean moves dt/m per N
        params = self._params(env)
        return lipschitz_tv(env.noise_std, 1.0, float(params.dt), float(params.mass))

    def settings(self, env, inner_loop):
        params = self._params(env)
        return {
            "dt": _f32(params.dt), "mass": _f32(params.mass),
            "motor_time_constant": float(env.motor_time_constant),
            "force_max": float(env.force_max), "cost_margin": 0.0,
            "command_max": float(inner_loop.command_max),
        }
