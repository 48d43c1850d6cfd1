"""The motor-driven cart as a :class:`~cascade_rl.plants.CascadePlant` (PI force loop)."""

from __future__ import annotations

from cascade_rl.plants.base import CascadePlant
from cascade_rl.plants.declarations import PlantLabels, PlantTask, SafetyModel
from cascade_rl.plants.motor_cart import physics as cart
from cascade_rl.plants.motor_cart.config import MotorCartEnvConfig, MotorCartInnerLoopConfig
from cascade_rl.plants.motor_cart.envs import PHYSICS, make_closed_loop_env
from cascade_rl.plants.pi_loop import pi_error_state
from cascade_rl.plants.schema import GainAxis
from cascade_rl.plants.schema import as_decimal as _f32
from cascade_rl.plants.schema import as_float64 as _f64
from cascade_rl.safety import lipschitz_tv

__all__ = ["MotorCartPlant"]


def _params(env) -> cart.MotorCartParams:
    return cart.MotorCartParams(noise_std=env.noise_std,
                                motor_time_constant=env.motor_time_constant)


def _error_dynamics(gains, env, inner_loop):
    params = _params(env)
    return cart.error_dynamics(_f64(gains["k_p"]), _f64(gains["k_i"]), float(params.dt),
                               float(params.motor_time_constant))


def _lipschitz(env):
    # the force enters v_{t+1} = v_t + (f/m) dt + w: the mean moves dt/m per N
    params = _params(env)
    return lipschitz_tv(env.noise_std, 1.0, float(params.dt), float(params.mass))


class MotorCartPlant(CascadePlant):
    """The motor-driven cart of ``docs/motor_cart.md`` (PI force loop, no rate filter)."""

    name = "motor_cart"
    physics = PHYSICS
    env_config = MotorCartEnvConfig
    inner_loop_config = MotorCartInnerLoopConfig
    gains = (GainAxis("k_p", r"$k_p$", 0.0, 1000.0), GainAxis("k_i", r"$k_i$ (1/s)", 0.0, 10000.0))
    #: start at the goal with no speed (the goal ball [0.7, 0.9] m is inside the safe set); the
    #: wall x <= 1 (velocity v); the networks' scaling: centre and spread of the track
    task = PlantTask(anchor=(0.8, 0.0),
                     final_distance=lambda s: (s[..., 0] - cart.MotorCartTask().goal_x).abs(),
                     wall=(0, 1, 1.0), goal_index=(0,), obs_loc=(-0.5, 0.0), obs_scale=(1.0, 1.0))
    #: the error state [f_t - f*_t, k_i q_{t-1} - f*_t] (N): "controller_state" holds q_{t-1}
    safety = SafetyModel(error_dynamics=_error_dynamics, error_state=pi_error_state,
                         lipschitz=_lipschitz,
                         control_bounds=lambda il: (-il.command_max, il.command_max))
    labels = PlantLabels(
        tracking_title=r"mean tracking error $|f - f^*|$ (N)", tracking_unit="N",
        cost_text="1{x > 1}",
        saturated_reason="motor command saturated (linear certificate does not apply)",
    )

    def params(self, env) -> cart.MotorCartParams:
        return _params(env)

    def make_closed_loop_env(self, env, inner_loop, batch_size, gains, *, seed, device="cpu"):
        return make_closed_loop_env(
            batch_size, gains["k_p"], gains["k_i"], device=device, params=_params(env),
            max_steps=env.max_steps, force_max=env.force_max,
            command_max=inner_loop.command_max, cost_margin=0.0, seed=seed,
        )

    def action_bounds(self, env):
        return [-float(env.force_max)], [float(env.force_max)]

    def settings(self, env, inner_loop):
        params = _params(env)
        return {
            "dt": _f32(params.dt), "mass": _f32(params.mass),
            "motor_time_constant": float(env.motor_time_constant),
            "force_max": float(env.force_max), "cost_margin": 0.0,
            "command_max": float(inner_loop.command_max),
        }
