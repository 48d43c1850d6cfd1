"""Training-only task shaping: a look-ahead safety cost and a dense pull toward a goal point.

Both act on the post-step *state* the env owns (``("next", "outer_state")``), never on the
observation, so observation transforms do not change them; both are for the training env only
(transfer, sweep and certify evaluate the plant's true reward and cost).

* :class:`LookaheadCost`: ``c = max(c, 1{x + tau·v > x_max - margin})``, the wall cost of the
  position predicted ``tau`` seconds ahead at the current velocity. A policy trained under it
  must have slowed down before it gets near the wall ("gentler as it gets closer"), which is
  what an inner loop that lags the reference needs: the full-order plant overshoots the reduced
  model by roughly the velocity times the loop's lag.
* :class:`GoalShaping`: ``r = r - coeff·||p - target||`` (a linear distance, so its pull does
  not vanish near the target as the task's quadratic term does), with ``target`` a point
  strictly inside the safe part of the goal region.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

from cascade_rl.transforms.inner_loop import deep_clone
from cascade_rl.transforms.tensor_part import TensorPart
from cascade_rl.validation import check_positive

__all__ = ["LookaheadCost", "GoalShaping"]


def _check_finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


class LookaheadCost(Transform):
    """Raises the cost where the position ``horizon`` seconds ahead crosses the (tightened) wall.

    ``("next", "cost") <- max(cost, 1{x + horizon·v > x_max - margin})`` with ``x``, ``v`` the
    entries ``position_index``, ``velocity_index`` of the post-step state ``state_key``.
    ``horizon = 0`` gives back the plain (tightened) wall cost.

    Args:
        position_index (int): entry of the state that the wall bounds (e.g. ``p_x``: 0).
        velocity_index (int): its velocity's entry (``v_x``: 1).
        x_max (float): the wall, safe set ``x <= x_max``.

    Keyword Args:
        horizon (float): look-ahead in s (>= 0). Defaults to 0.
        margin (float): tightening of the wall in the state's units (>= 0). Defaults to 0.
        state_key (NestedKey): the env's state entry. Defaults to ``"outer_state"``.
        cost_key (NestedKey): the cost entry. Defaults to ``"cost"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from tensordict import TensorDict
        >>> from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv
        >>> env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[2], seed=0),
        ...                      LookaheadCost(0, 1, 9.0, horizon=1.0))
        >>> s0 = torch.tensor([[8.5, 0.0, 9.0, 0.0], [8.5, 0.8, 9.0, 0.0]])
        >>> td = env.reset(TensorDict({"outer_state": s0}, [2]))
        >>> env.step(td.set("action", torch.zeros(2, 2)))["next", "cost"].squeeze(-1)
        tensor([0., 1.])
    """

    def __init__(self, position_index: int, velocity_index: int, x_max: float, *,
                 horizon: float = 0.0, margin: float = 0.0,
                 state_key: NestedKey = "outer_state", cost_key: NestedKey = "cost"):
        super().__init__(in_keys=[], out_keys=[])
        self.position_index, self.velocity_index = int(position_index), int(velocity_index)
        self.x_max = _check_finite("x_max", x_max)
        self.horizon = float(check_positive("horizon", horizon, allow_zero=True))
        self.margin = float(check_positive("margin", margin, allow_zero=True))
        self.state_key, self.cost_key = state_key, cost_key

    def clone(self) -> LookaheadCost:
        return deep_clone(self)

    def shape_cost(self, state: torch.Tensor, cost: torch.Tensor) -> torch.Tensor:
        """The shaped cost ``[*B, 1]`` of post-step states ``[*B, n]`` and their cost."""
        x = state[..., self.position_index:self.position_index + 1]
        v = state[..., self.velocity_index:self.velocity_index + 1]
        ahead = (x + self.horizon * v > self.x_max - self.margin).to(cost.dtype)
        return torch.maximum(cost, ahead)

    def _tensor_step(self, env) -> TensorPart:
        """Its part of the tensor step (:class:`~cascade_rl.transforms.tensor_part.TensorPart`):
        :meth:`shape_cost` on the post-step state."""
        def forward(carry, values, new):
            values[self.cost_key] = self.shape_cost(values[self.state_key], values[self.cost_key])

        return TensorPart(reads=(self.state_key, self.cost_key), forward=forward)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
              ) -> TensorDictBase:
        next_tensordict.set(self.cost_key, self.shape_cost(next_tensordict.get(self.state_key),
                                                           next_tensordict.get(self.cost_key)))
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("LookaheadCost acts on env steps only: use it inside a TransformedEnv")


class GoalShaping(Transform):
    """Adds ``-coeff·||p - target||`` to the reward, ``p`` the state entries ``position_index``.

    Args:
        position_index (sequence of int): the state entries of the position (quadrotor:
            ``[0, 2]`` = ``(p_x, p_z)``).
        target (sequence of float): the point to pull toward, one value per entry.

    Keyword Args:
        coeff (float): reward per unit of distance per step (>= 0). Defaults to 0.
        state_key (NestedKey): the env's state entry. Defaults to ``"outer_state"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from tensordict import TensorDict
        >>> from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv
        >>> env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[1], seed=0),
        ...                      GoalShaping([0, 2], [8.925, 9.0], coeff=1.0))
        >>> s0 = torch.tensor([[8.925, 0.0, 8.0, 0.0]])
        >>> td = env.reset(TensorDict({"outer_state": s0}, [1]))
        >>> r = env.step(td.set("action", torch.zeros(1, 2)))["next", "reward"]
        >>> round(r.item(), 3)  # -(0.075² + 1²)/100 - 1.0
        -1.01
    """

    def __init__(self, position_index: Sequence[int], target: Sequence[float], *,
                 coeff: float = 0.0, state_key: NestedKey = "outer_state"):
        super().__init__(in_keys=[], out_keys=[])
        index = [int(i) for i in position_index]
        target = [_check_finite("target", t) for t in target]
        if len(index) != len(target) or not index:
            raise ValueError(f"target must have one value per position entry {index}, got "
                             f"{target}")
        self.register_buffer("index", torch.tensor(index, dtype=torch.long))
        self.register_buffer("target", torch.tensor(target, dtype=torch.float32))
        self.coeff = float(check_positive("coeff", coeff, allow_zero=True))
        self.state_key = state_key

    def clone(self) -> GoalShaping:
        return deep_clone(self)

    def shape_reward(self, state: torch.Tensor, reward: torch.Tensor) -> torch.Tensor:
        """The shaped reward ``[*B, 1]`` of post-step states ``[*B, n]`` and their reward."""
        p = state.index_select(-1, self.index.to(state.device))
        dist = (p - self.target.to(state.device)).norm(dim=-1, keepdim=True)
        return reward - self.coeff * dist.to(reward.dtype)

    def _tensor_step(self, env) -> TensorPart:
        """Its part of the tensor step (:class:`~cascade_rl.transforms.tensor_part.TensorPart`):
        :meth:`shape_reward` on the post-step state."""
        key = env.reward_key

        def forward(carry, values, new):
            values[key] = self.shape_reward(values[self.state_key], values[key])

        return TensorPart(reads=(self.state_key, key), forward=forward)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
              ) -> TensorDictBase:
        key = self.parent.reward_key
        next_tensordict.set(key, self.shape_reward(next_tensordict.get(self.state_key),
                                                   next_tensordict.get(key)))
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("GoalShaping acts on env steps only: use it inside a TransformedEnv")
