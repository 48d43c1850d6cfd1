"""The planar quadrotor as a :class:`~cascade_rl.plants.CascadePlant` (PD pitch loop + filter)."""

from __future__ import annotations

import torch

from cascade_rl.envs.closed_loop import ClosedLoopEnv
from cascade_rl.plants.base import CascadePlant
from cascade_rl.plants.declarations import Bounds, PlantLabels, PlantTask, SafetyModel
from cascade_rl.plants.quadrotor import physics as quad
from cascade_rl.plants.quadrotor.config import QuadrotorEnvConfig, QuadrotorInnerLoopConfig
from cascade_rl.plants.quadrotor.envs import PHYSICS
from cascade_rl.plants.quadrotor.error_dynamics import error_dynamics
from cascade_rl.plants.quadrotor.paper_region import paper_region
from cascade_rl.plants.schema import GainAxis
from cascade_rl.plants.schema import as_float64 as _f64
from cascade_rl.safety import lipschitz_tv
from cascade_rl.transforms import PDController, ReferenceRateFilter

__all__ = ["QuadrotorPlant", "make_closed_loop_env"]

#: the task's goal and safe set (what reward_cost reads): the one place of the wall at 9 m
GOAL = quad.QuadrotorTask()


def _final_distance(outer):
    return torch.hypot(outer[..., 0] - GOAL.goal_x, outer[..., 2] - GOAL.goal_z)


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
    #: [dF, theta*] within [-dF_max, dF_max] x [-theta_max, theta_max]; |M| <= moment_max
    action = Bounds(("dF_max", "theta_max"))
    control = Bounds(("moment_max",))
    #: the wall p_x <= x_max (velocity v_x), the goal (p_x, p_z); the networks' observation
    #: scaling: centre of the arena, typical spread; the default actor's gentle brake:
    #: |dF| <= 5 N, -0.3 <= theta* <= 0.1 rad (docs/transfer.md)
    task = PlantTask(goal=GOAL, anchor=(8.925, 0.0, 9.0, 0.0), final_distance=_final_distance,
                     wall=(0, 1, GOAL.x_max), goal_index=(0, 2), obs_loc=(5.0, 0.0, 5.0, 0.0),
                     obs_scale=(4.0, 1.5, 4.0, 1.5), policy_bound=(5.0, 0.1),
                     policy_low=(5.0, 0.3))
    safety = SafetyModel(error_dynamics=_error_dynamics, error_state=_error_state,
                         lipschitz=_lipschitz, transition_gap=_transition_gap)
    labels = PlantLabels(
        tracking_title=r"mean tracking error $|\theta - \theta^*|$ (rad)", tracking_unit="rad",
        cost_text=f"1{{p_x > {GOAL.x_max:g}}}",
        saturated_reason="pitch moment saturated (linear certificate does not apply)",
    )
    #: the seed table's figures around the paper's region (other plants declare none)
    paper_region = staticmethod(paper_region)

    def controller(self, gains, params, inner_loop):
        # M = -K_p (theta - theta*) - K_d (theta_dot - est), K_p = J omega_n^2, K_d = 2 J zeta
        # omega_n with the nominal J; it reads the filter's reference-rate estimate
        return PDController(gains["omega_n"], gains["zeta"], inertia=float(params.inertia),
                            position_index=[0], rate_index=[1])

    def reference_filter(self, params, inner_loop):
        return ReferenceRateFilter([PHYSICS.reference_index], dt=float(params.dt),
                                   time_constant=inner_loop.time_constant,
                                   reset_mode=inner_loop.reset_mode)


def make_closed_loop_env(batch_size=1, omega_n=6.0, zeta=0.7, *, seed=None, device="cpu",
                         deployment=None, **config) -> ClosedLoopEnv:
    """:meth:`QuadrotorPlant.closed_loop_env <cascade_rl.plants.CascadePlant.closed_loop_env>`
    from keyword values: the gains (scalars or ``[*B]``) and any ``env``/``inner_loop`` config
    field by name (``dF_max``, ``theta_max``, ``max_steps``, ``noise_std``, ``time_constant``,
    ``reset_mode``, ``moment_max``; the schemas' defaults otherwise).

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = make_closed_loop_env(4, omega_n=torch.tensor([2.0, 4, 6, 8]), zeta=0.5, seed=0)
        >>> check_env_specs(env)
        >>> env.rollout(5)["next", "tracking_error"].shape
        torch.Size([4, 5, 1])
        >>> env.inner_loop.gains["omega_n"]
        tensor([2., 4., 6., 8.])
    """
    return QuadrotorPlant().closed_loop_from_values(
        batch_size, {"omega_n": omega_n, "zeta": zeta}, seed=seed, device=device,
        deployment=deployment, **config)
