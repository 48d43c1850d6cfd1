"""A plant's physics as functions: what the generic reduced and full envs step.

A plant writes its physics once, as tensor functions, and gets both TorchRL envs from
:class:`~cascade_rl.envs.plant_env.ReducedEnv` and :class:`~cascade_rl.envs.plant_env.FullEnv`;
the two share the outer update, so the cascade identity holds by construction when
``reduced_step`` passes the reference where ``full_step`` passes the pre-step inner state
(``docs/new_plant.md``, "Conventions").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

__all__ = ["CascadePhysics"]

Tensor = torch.Tensor


@dataclass(frozen=True)
class CascadePhysics:
    """The functions and sizes of a cascade plant's dynamics (batch shape ``B``).

    Attributes:
        outer_dim (int): size of the outer state ``s`` (``"outer_state"``, ``"observation"``).
        inner_dim (int): size of the full plant's inner state ``x`` (``"inner_state"``).
        reduced_step (callable): ``(s [*B, outer_dim], a [*B, n_a], params, noise) -> s'``: the
            reduced model's step from the clipped reduced action.
        full_step (callable): ``(s, x [*B, inner_dim], u [*B, n_u], params, noise) -> (s', x')``:
            the full model's step from the clipped plant action; the outer update reads the
            pre-step ``x``.
        sample_outer (callable): ``(shape, generator, device) -> s_0 [*shape, outer_dim]``.
        reward_cost (callable): ``(s' [*B, outer_dim], task, margin) -> (reward, cost)``, each
            ``[*B, 1]``, of a post-step outer state (``task``: the plant's ``task.goal``, the
            env's ``task`` argument; ``margin``: the training-only tightening).
        noise_dim (int): standard-normal draws per step and env (``noise``: ``[*B, noise_dim]``,
            or ``None`` when the env's ``params.noise_std`` is 0). Defaults to 1.
        params (callable): ``() -> params``: the default parameters (a
            :class:`~cascade_rl.plants.PlantParams` subclass: validated tensors).
        reference_index (int): the cascade's layout: the reduced-action entry that is the inner
            reference (it stands for the tracked inner state in ``reduced_step``). Defaults to 0.
        control_index (int): the plant-input entry the inner loop drives. Defaults to 0.
        input_offset (callable, optional): ``params -> offset`` (a tensor broadcastable to the
            batch): the plant input's feed-through entries are the reduced action's other
            entries plus it (the quadrotor's hover thrust ``m g``: ``F = m g + dF``). The inner
            loop adds the nominal one; the full env's bounds are the reduced ones plus the
            deployed plant's. ``None``: 0.
    """

    outer_dim: int
    inner_dim: int
    reduced_step: Callable[[Tensor, Tensor, Any, Tensor | None], Tensor]
    full_step: Callable[[Tensor, Tensor, Tensor, Any, Tensor | None], tuple[Tensor, Tensor]]
    sample_outer: Callable[..., Tensor]
    reward_cost: Callable[[Tensor, Any, float], tuple[Tensor, Tensor]]
    params: Callable[[], Any]
    noise_dim: int = 1
    reference_index: int = 0
    control_index: int = 0
    input_offset: Callable[[Any], Tensor] | None = None
