"""The reduced- and full-order envs of any cascade plant, built from its :class:`CascadePhysics`.

:class:`ReducedEnv` (state ``"outer_state"``; action: the reduced action, e.g. the inner
reference) and :class:`FullEnv` (state ``"outer_state"`` and ``"inner_state"``, zeros at reset;
action: the plant input) are :class:`~cascade_rl.envs.CascadeEnvBase` envs whose three hooks call
the physics' functions, so a plant writes no env class: the base does the specs, resets,
clipping to the action bounds (low and high each on its own), horizon, seeding, per-env
parameters, process noise and finite checks.

Examples:
    >>> from torchrl.envs.utils import check_env_specs
    >>> from cascade_rl.plants.motor_cart.envs import PHYSICS
    >>> from cascade_rl.plants.motor_cart.physics import MotorCartTask
    >>> env = ReducedEnv(PHYSICS, torch.tensor([-2.0]), torch.tensor([2.0]), batch_size=[3],
    ...                  task=MotorCartTask(), max_steps=5, seed=0)
    >>> check_env_specs(env)
    >>> env.rollout(5)["next", "outer_state"].shape
    torch.Size([3, 5, 2])
"""

from __future__ import annotations

from dataclasses import fields

import torch

from cascade_rl.envs.base import INNER_STATE, OUTER_STATE, CascadeEnvBase
from cascade_rl.envs.physics import CascadePhysics

__all__ = ["ReducedEnv", "FullEnv"]


class _PhysicsEnv(CascadeEnvBase):
    """Sampling, reward and cost from the physics (both envs)."""

    def __init__(self, physics: CascadePhysics, state_dims, action_low, action_high, *,
                 params=None, task=None, param_sampler=None, **kwargs):
        self.physics = physics
        self.task = task
        self.param_sampler = param_sampler
        super().__init__(state_dims, action_low, action_high,
                         params=physics.params() if params is None else params, **kwargs)

    def _reset(self, tensordict=None, **kwargs):
        if self.param_sampler is not None:
            self._redraw_params(tensordict)
        return super()._reset(tensordict, **kwargs)

    def _redraw_params(self, tensordict) -> None:
        """New parameters for the rows being reset (all rows without a mask), drawn by
        ``param_sampler(batch_shape, self.rng)`` after nothing else of the reset (the
        initial states are sampled after it, from the same generator)."""
        drawn = self.param_sampler(self.batch_size, self.rng)
        if not isinstance(drawn, type(self.params)):
            raise ValueError(f"param_sampler returned {type(drawn).__name__}, the env steps "
                             f"{type(self.params).__name__}")
        self._check_params(drawn, self.batch_size)
        drawn = drawn.to(self.device)
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is not None:
            mask = self._checked_mask(reset).reshape(self.batch_size)
            drawn = type(drawn)(**{
                f.name: torch.where(mask, getattr(drawn, f.name).expand(self.batch_size),
                                    getattr(self.params, f.name).expand(self.batch_size))
                for f in fields(drawn)})
        self.params = drawn
        std = getattr(drawn, "noise_std", None)
        self._noisy = std is not None and bool((std > 0).any())

    def _sample_state(self, shape):
        return {OUTER_STATE: self.physics.sample_outer(shape, self.rng, self.device)}

    def _reward_cost(self, next_state):
        return self.physics.reward_cost(next_state[OUTER_STATE], self.task, self.cost_margin)

    def _draws(self, outer: torch.Tensor):
        return self._noise(outer.shape[:-1], self.physics.noise_dim)


class ReducedEnv(_PhysicsEnv):
    """The reduced-order model: the reduced action (the inner reference in place of the inner
    state) drives the outer state through ``physics.reduced_step``.

    Args:
        physics (CascadePhysics): the plant's physics.
        action_low (Tensor): ``[n_a]`` lower bound of the reduced action.
        action_high (Tensor): ``[n_a]`` upper bound.

    Keyword Args:
        params: the physics' parameters (default ``physics.params()``); fields may carry ``B``.
        param_sampler (callable, optional): ``(batch_shape, generator) -> params``: new
            parameters at every reset for the rows reset (domain randomisation, drawn i.i.d.
            per episode from the env's generator before the initial states).
        task: what ``physics.reward_cost`` receives as its task (the plant's ``task.goal``:
            goal and safe set); ``None`` by default.
        **kwargs: :class:`~cascade_rl.envs.CascadeEnvBase`'s (``batch_size``, ``device``,
            ``max_steps``, ``cost_margin``, ``seed``).
    """

    def __init__(self, physics: CascadePhysics, action_low: torch.Tensor,
                 action_high: torch.Tensor, **kwargs):
        super().__init__(physics, {OUTER_STATE: physics.outer_dim}, action_low, action_high,
                         **kwargs)

    def _transition(self, state, action):
        outer = state[OUTER_STATE]
        return {OUTER_STATE: self.physics.reduced_step(outer, action, self.params,
                                                       self._draws(outer))}


class FullEnv(_PhysicsEnv):
    """The full-order model: the plant input drives the inner state, whose pre-step value
    drives the outer state (``physics.full_step``); ``"inner_state"`` is zero at reset unless
    given.

    Args:
        physics (CascadePhysics): the plant's physics.
        action_low (Tensor): ``[n_u]`` lower bound of the plant input.
        action_high (Tensor): ``[n_u]`` upper bound.

    Keyword Args:
        params, task, **kwargs: as :class:`ReducedEnv`.
    """

    def __init__(self, physics: CascadePhysics, action_low: torch.Tensor,
                 action_high: torch.Tensor, **kwargs):
        super().__init__(physics, {OUTER_STATE: physics.outer_dim,
                                   INNER_STATE: physics.inner_dim},
                         action_low, action_high, **kwargs)

    def _sample_state(self, shape):
        return {**super()._sample_state(shape),
                INNER_STATE: torch.zeros((*shape, self.physics.inner_dim), device=self.device)}

    def _transition(self, state, action):
        outer, inner = state[OUTER_STATE], state[INNER_STATE]
        nxt_outer, nxt_inner = self.physics.full_step(outer, inner, action, self.params,
                                                      self._draws(outer))
        return {OUTER_STATE: nxt_outer, INNER_STATE: nxt_inner}
