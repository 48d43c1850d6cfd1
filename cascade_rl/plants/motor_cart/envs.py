"""Reduced- and full-order motor-cart envs (``docs/motor_cart.md``; the closed loop is
:meth:`MotorCartPlant.closed_loop_env <cascade_rl.plants.CascadePlant.closed_loop_env>`).

A second cascade plant on the generic envs (:mod:`cascade_rl.envs.plant_env`) and the same
inner-loop transform as the quadrotor: a cart on a rail whose motor force lags its command.

Key layout (batch shape ``B``):

============================  ==========  ================================================
key                           shape       meaning
============================  ==========  ================================================
``"outer_state"``             ``[*B, 2]``  ``[x, v]`` (m, m/s): the env's state
``"inner_state"`` (full)      ``[*B, 1]``  ``[f]`` (N): the motor force, the env's state
``"observation"``             ``[*B, 2]``  a copy of ``"outer_state"`` (what the policy sees)
``"action"`` (reduced)        ``[*B, 1]``  ``[f*]`` (N): the force reference
``"action"`` (full)           ``[*B, 1]``  ``[u]`` (N): the motor command
``"controller_state"`` (cl.)  ``[*B, 1]``  the PI integrator ``q`` (N·s)
``"step_count"``              ``[*B, 1]``  steps since reset (int64)
``("next", "reward")``        ``[*B, 1]``  task reward of the post-step state
``("next", "cost")``          ``[*B, 1]``  ``1{x > x_max - cost_margin}`` of the post-step state
============================  ==========  ================================================
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchrl.data import Bounded

from cascade_rl.envs.physics import CascadePhysics
from cascade_rl.envs.plant_env import FullEnv, ReducedEnv
from cascade_rl.plants.motor_cart import physics as cart
from cascade_rl.validation import check_positive

__all__ = ["PHYSICS", "ReducedMotorCartEnv", "FullMotorCartEnv", "reduced_action_spec"]


def _full_step(outer, force, command, params, noise):
    return cart.outer_step(outer, force, params, noise), cart.inner_step(force, command, params)


def _reward_cost(outer, task, margin):
    return cart.reward(outer, task), cart.cost(outer, task, margin)


#: The cart's physics for the generic envs: outer ``[x, v]``, inner ``[f]``; reduced action
#: ``[f*]``, plant input ``[u]``.
PHYSICS = CascadePhysics(outer_dim=2, inner_dim=1, reduced_step=cart.outer_step,
                         full_step=_full_step, sample_outer=cart.sample_initial_state,
                         reward_cost=_reward_cost, params=cart.MotorCartParams)


def reduced_action_spec(batch_size: Sequence[int], force_max: float = 2.0,
                        device=None) -> Bounded:
    """Reduced action spec: ``[f*] ∈ [-force_max, force_max]`` (N)."""
    force_max = float(check_positive("force_max", force_max))
    high = torch.tensor([force_max], device=device).expand(*batch_size, 1)
    return Bounded(-high.clone(), high.clone(), device=device)


class ReducedMotorCartEnv(ReducedEnv):
    """Reduced-order cart: the force reference ``f*`` acts on the cart directly.

    State ``"outer_state"`` = ``[x, v]``; action ``[f*]`` clipped to ``[-force_max, force_max]``.

    Keyword Args:
        force_max (float): force-reference bound in N. Defaults to 2.
        max_steps (int): horizon T. Defaults to 100 (5 s).
        **kwargs: :class:`~cascade_rl.envs.plant_env.ReducedEnv`'s: ``batch_size``, ``device``,
            ``params`` (:class:`MotorCartParams`), ``task`` (:class:`MotorCartTask`),
            ``cost_margin`` (m), ``seed``.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = ReducedMotorCartEnv(batch_size=[4], seed=0)
        >>> check_env_specs(env)
        >>> env.rollout(3)["next", "outer_state"].shape
        torch.Size([4, 3, 2])
    """

    def __init__(self, *, force_max: float = 2.0, max_steps: int = 100, **kwargs):
        spec = reduced_action_spec((), force_max)
        kwargs.setdefault("task", cart.MotorCartTask())
        super().__init__(PHYSICS, spec.space.low, spec.space.high, max_steps=max_steps,
                         **kwargs)


class FullMotorCartEnv(FullEnv):
    """Full-order cart with the motor command ``[u]`` (N) as its action.

    State: ``"outer_state"`` = ``[x, v]`` and ``"inner_state"`` = ``[f]`` (zero at reset unless
    given). The command is clipped to ``|u| <= command_max``.

    Keyword Args:
        command_max (float): motor-command bound in N. Defaults to 10 (our choice).
        max_steps (int): horizon T. Defaults to 100.
        **kwargs: as :class:`ReducedMotorCartEnv`.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = FullMotorCartEnv(batch_size=[2], seed=0)
        >>> check_env_specs(env)
        >>> env.reset()["inner_state"]
        tensor([[0.],
                [0.]])
    """

    def __init__(self, *, command_max: float = 10.0, max_steps: int = 100, **kwargs):
        command_max = float(check_positive("command_max", command_max))
        kwargs.setdefault("task", cart.MotorCartTask())
        super().__init__(PHYSICS, torch.tensor([-command_max]), torch.tensor([command_max]),
                         max_steps=max_steps, **kwargs)

