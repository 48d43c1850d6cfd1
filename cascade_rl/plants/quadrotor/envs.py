"""Reduced- and full-order planar quadrotor envs (``docs/spec.md`` §1-§3; the closed loop is
:meth:`QuadrotorPlant.closed_loop_env <cascade_rl.plants.CascadePlant.closed_loop_env>`).

Key layout (batch shape ``B``):

============================  ==========  ================================================
key                           shape       meaning
============================  ==========  ================================================
``"outer_state"``             ``[*B, 4]``  ``[p_x, v_x, p_z, v_z]`` (m, m/s): the env's state
``"inner_state"`` (full)      ``[*B, 2]``  ``[theta, theta_dot]`` (rad, rad/s): the env's state
``"observation"``             ``[*B, 4]``  a copy of ``"outer_state"`` (what the policy sees)
``"action"`` (reduced)        ``[*B, 2]``  ``[dF, theta*]`` (N, rad), ``F = m g + dF``
``"action"`` (full)           ``[*B, 2]``  ``[F, M]`` (N, N·m)
``"step_count"``              ``[*B, 1]``  steps since reset (int64)
``("next", "reward")``        ``[*B, 1]``  task reward of the post-step state
``("next", "cost")``          ``[*B, 1]``  ``1{p_x > 9 - cost_margin}`` of the post-step state
============================  ==========  ================================================
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchrl.data import Bounded

from cascade_rl.envs.physics import CascadePhysics
from cascade_rl.envs.plant_env import FullEnv, ReducedEnv
from cascade_rl.plants.quadrotor import physics as quad
from cascade_rl.plants.quadrotor.config import QuadrotorEnvConfig, QuadrotorInnerLoopConfig
from cascade_rl.validation import check_positive

__all__ = ["PHYSICS", "ReducedQuadrotorEnv", "FullQuadrotorEnv", "reduced_action_spec"]


def _reduced_step(outer, action, params, noise):
    hover = params.hover_thrust
    thrust = hover.unsqueeze(-1) if hover.ndim else hover  # [*B, 1] or scalar
    return quad.outer_step(outer, thrust + action[..., 0:1], action[..., 1:2], params, noise)


def _full_step(outer, inner, action, params, noise):
    return (quad.outer_step(outer, action[..., 0:1], inner[..., 0:1], params, noise),
            quad.inner_step(inner, action[..., 1:2], params))


def _reward_cost(outer, task, margin):
    return quad.reward(outer, task), quad.cost(outer, task, margin)


#: The planar quadrotor's physics for the generic envs: outer ``[p_x, v_x, p_z, v_z]``, inner
#: ``[theta, theta_dot]``; reduced action ``[dF, theta*]``, plant input ``[F, M]``.
PHYSICS = CascadePhysics(outer_dim=4, inner_dim=2, reduced_step=_reduced_step, reference_index=1,
                         full_step=_full_step, sample_outer=quad.sample_initial_state,
                         reward_cost=_reward_cost, params=quad.QuadrotorParams, noise_dim=2,
                         control_index=1, input_offset=lambda p: p.hover_thrust)


#: The defaults of the envs below: the config schema's, the one place they are written.
_ENV, _LOOP = QuadrotorEnvConfig, QuadrotorInnerLoopConfig


def reduced_action_spec(batch_size: Sequence[int], dF_max: float = _ENV.dF_max,
                        theta_max: float = _ENV.theta_max, device=None) -> Bounded:
    """Reduced action spec: ``[dF, theta*] ∈ [-dF_max, dF_max] × [-theta_max, theta_max]``."""
    dF_max = float(check_positive("dF_max", dF_max))
    theta_max = float(check_positive("theta_max", theta_max))
    high = torch.tensor([dF_max, theta_max], device=device).expand(*batch_size, 2)
    return Bounded(-high.clone(), high.clone(), device=device)


class ReducedQuadrotorEnv(ReducedEnv):
    """Reduced-order quadrotor: the pitch reference ``theta*`` is an input (paper §VI).

    State ``"outer_state"`` = ``[p_x, v_x, p_z, v_z]``; action ``[dF, theta*]`` clipped to
    ``[-dF_max, dF_max] × [-theta_max, theta_max]``.

    Keyword Args:
        dF_max (float): thrust-increment bound in N. Defaults to 5.
        theta_max (float): pitch-reference bound in rad. Defaults to 0.5.
        max_steps (int): horizon T. Defaults to 200 (10 s).
        **kwargs: :class:`~cascade_rl.envs.plant_env.ReducedEnv`'s: ``batch_size``, ``device``,
            ``params`` (:class:`QuadrotorParams`), ``task`` (:class:`QuadrotorTask`),
            ``cost_margin`` (m: cost ``1{p_x > 9 - cost_margin}``), ``seed``.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = ReducedQuadrotorEnv(batch_size=[4], seed=0)
        >>> check_env_specs(env)
        >>> env.reward_key, env.rollout(3)["next", "cost"].shape
        ('reward', torch.Size([4, 3, 1]))
    """

    def __init__(self, *, dF_max: float = _ENV.dF_max, theta_max: float = _ENV.theta_max,
                 max_steps: int = _ENV.max_steps, **kwargs):
        spec = reduced_action_spec((), dF_max, theta_max)
        kwargs.setdefault("task", quad.QuadrotorTask())
        super().__init__(PHYSICS, spec.space.low, spec.space.high, max_steps=max_steps,
                         **kwargs)


class FullQuadrotorEnv(FullEnv):
    """Full-order quadrotor with inputs ``[F, M]`` (thrust in N, pitch moment in N·m).

    State: ``"outer_state"`` = ``[p_x, v_x, p_z, v_z]`` and ``"inner_state"`` =
    ``[theta, theta_dot]`` (zeros at reset unless given). Actions are clipped to
    ``F ∈ [m g - dF_max, m g + dF_max]`` (so the closed loop applies the same thrust as the
    reduced model) and ``|M| <= moment_max``.

    Keyword Args:
        dF_max (float): thrust bound around hover in N. Defaults to 5.
        moment_max (float): pitch-moment bound in N·m. Defaults to 10 (our choice: far above
            what the paper's gain grid commands, so it never binds there).
        max_steps (int): horizon T. Defaults to 200.
        params (QuadrotorParams, optional): physics; with per-env masses (``[*B]`` fields) the
            thrust bounds are per env, ``[m_b g - dF_max, m_b g + dF_max]``.
        **kwargs: as :class:`ReducedQuadrotorEnv`.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = FullQuadrotorEnv(batch_size=[2], seed=0)
        >>> check_env_specs(env)
        >>> env.reset()["inner_state"]
        tensor([[0., 0.],
                [0., 0.]])
    """

    def __init__(self, *, dF_max: float = _ENV.dF_max, moment_max: float = _LOOP.moment_max,
                 max_steps: int = _ENV.max_steps, params: quad.QuadrotorParams | None = None,
                 **kwargs):
        dF_max = float(check_positive("dF_max", dF_max))
        moment_max = float(check_positive("moment_max", moment_max))
        hover = (params or quad.QuadrotorParams()).hover_thrust
        if hover.ndim:  # per-env masses: the thrust bounds [*B, 2] follow each env's hover
            hover = hover.unsqueeze(-1)
            moment = torch.full_like(hover, moment_max)
            low = torch.cat((hover - dF_max, -moment), -1)
            high = torch.cat((hover + dF_max, moment), -1)
        else:
            hover = float(hover)
            low = torch.tensor([hover - dF_max, -moment_max])
            high = torch.tensor([hover + dF_max, moment_max])
        kwargs.setdefault("task", quad.QuadrotorTask())
        super().__init__(PHYSICS, low, high, params=params, max_steps=max_steps, **kwargs)

