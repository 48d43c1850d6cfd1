"""The motor-driven cart as a :class:`~cascade_rl.plants.CascadePlant` (PI force loop)."""

from __future__ import annotations

from cascade_rl.envs.closed_loop import ClosedLoopEnv
from cascade_rl.plants.base import CascadePlant
from cascade_rl.plants.declarations import Bounds, PlantLabels, PlantTask, SafetyModel
from cascade_rl.plants.motor_cart import physics as cart
from cascade_rl.plants.motor_cart.config import MotorCartEnvConfig, MotorCartInnerLoopConfig
from cascade_rl.plants.motor_cart.envs import PHYSICS
from cascade_rl.plants.pi_loop import pi_error_state
from cascade_rl.plants.schema import GainAxis
from cascade_rl.plants.schema import as_float64 as _f64
from cascade_rl.safety import lipschitz_tv
from cascade_rl.transforms import PIController

__all__ = ["MotorCartPlant", "make_closed_loop_env"]

#: the task's goal and safe set (what reward_cost reads)
GOAL = cart.MotorCartTask()


def _params(env) -> cart.MotorCartParams:
    return MotorCartPlant().params(env)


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
    action = Bounds(("force_max",))
    control = Bounds(("command_max",))
    task = PlantTask(goal=GOAL, anchor=(GOAL.goal_x, 0.0),
                     final_distance=lambda s: (s[..., 0] - GOAL.goal_x).abs(),
                     wall=(0, 1, GOAL.x_max), goal_index=(0,), obs_loc=(-0.5, 0.0),
                     obs_scale=(1.0, 1.0))
    #: the error state [f_t - f*_t, k_i q_{t-1} - f*_t] (N): "controller_state" holds q_{t-1}
    safety = SafetyModel(error_dynamics=_error_dynamics, error_state=pi_error_state,
                         lipschitz=_lipschitz)
    labels = PlantLabels(
        tracking_title=r"mean tracking error $|f - f^*|$ (N)", tracking_unit="N",
        cost_text=f"1{{x > {GOAL.x_max:g}}}",
        saturated_reason="motor command saturated (linear certificate does not apply)",
    )

    def controller(self, gains, params, inner_loop):
        # u = k_p e + k_i q, e = f* - f, q <- q + dt e (the nominal dt)
        return PIController(gains["k_p"], gains["k_i"], dt=float(params.dt), tracked_index=[0])


def make_closed_loop_env(batch_size=1, k_p=1.0, k_i=8.0, *, seed=None, device="cpu",
                         deployment=None, **config) -> ClosedLoopEnv:
    """:meth:`MotorCartPlant.closed_loop_env <cascade_rl.plants.CascadePlant.closed_loop_env>`
    from keyword values: the gains (scalars or ``[*B]``) and any ``env``/``inner_loop`` config
    field by name (``force_max``, ``motor_time_constant``, ``max_steps``, ``noise_std``,
    ``command_max``; the schemas' defaults otherwise).

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> import torch
        >>> from cascade_rl.plants.motor_cart import ReducedMotorCartEnv
        >>> env = make_closed_loop_env(3, k_p=torch.tensor([0.5, 1, 2]), seed=0)
        >>> check_env_specs(env)
        >>> env.action_spec == ReducedMotorCartEnv(batch_size=[3]).action_spec
        True
    """
    return MotorCartPlant().closed_loop_from_values(
        batch_size, {"k_p": k_p, "k_i": k_i}, seed=seed, device=device,
        deployment=deployment, **config)
