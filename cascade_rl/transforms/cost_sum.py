"""Per-episode sum of the safety cost, TorchRL's ``RewardSum`` for an entry outside the reward."""

from __future__ import annotations

from collections.abc import Sequence

from tensordict import TensorDictBase
from tensordict.utils import NestedKey, expand_as_right
from torchrl.data import Composite
from torchrl.envs.transforms import RewardSum
from torchrl.envs.transforms.utils import _get_reset

from cascade_rl.transforms.tensor_part import TensorPart

__all__ = ["CostSum"]


class CostSum(RewardSum):
    """Sums a per-step signal that is an *observation* (the cost ``("next", "cost")``) over
    each episode, exactly as :class:`~torchrl.envs.transforms.RewardSum` sums the reward.

    The cascade envs keep ``"reward"`` the only reward entry (so ``env.reward_key`` works and
    stock TorchRL losses and transforms see one reward) and emit ``"cost"`` ``[*B, 1]`` beside
    the observation; ``RewardSum`` insists on reward entries, so this subclass reads the specs
    from the observation spec instead. ``("next", "episode_cost")`` then holds the running
    sum, reset to 0 with the episode (partial resets honoured).

    Args:
        in_keys (sequence of NestedKey): the per-step entries. Defaults to ``["cost"]``.
        out_keys (sequence of NestedKey): the sums. Defaults to ``["episode_cost"]``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv
        >>> env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[2], seed=0), CostSum())
        >>> env.reward_key, env.rollout(3)["next", "episode_cost"].shape
        ('reward', torch.Size([2, 3, 1]))
    """

    def __init__(self, in_keys: Sequence[NestedKey] = ("cost",),
                 out_keys: Sequence[NestedKey] = ("episode_cost",)):
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))

    def _tensor_step(self, env) -> TensorPart:
        """Its part of the tensor step (:class:`~cascade_rl.transforms.tensor_part.TensorPart`):
        each running sum carried and increased by its entry's post-step value."""
        pairs = list(zip(self.in_keys, self.out_keys, strict=True))

        def forward(carry, values, new):
            for in_key, out_key in pairs:
                new[out_key] = carry[out_key] + values[in_key]

        return TensorPart(carry_keys=tuple(self.out_keys), reads=tuple(self.in_keys),
                          forward=forward)

    def _in_spec(self, in_key):
        """The parent's observation spec of ``in_key`` (a named error when there is none)."""
        obs = self.parent.full_observation_spec
        if in_key not in obs.keys(True, True):
            raise ValueError(f"CostSum: {in_key!r} is not an observation entry of the env")
        return obs[in_key]

    def _generate_episode_reward_spec(self) -> Composite:
        obs = self.parent.full_observation_spec
        out = Composite(shape=obs.shape, device=obs.device)
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            out[out_key] = self._in_spec(in_key).clone()
        return out

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        for in_key, reset_key, out_key in zip(
            self.in_keys, self.reset_keys, self.out_keys, strict=True
        ):
            value = tensordict.get(out_key, default=None)
            if value is None:
                value = self._in_spec(in_key).zero()
            else:
                reset = _get_reset(reset_key, tensordict)
                value = value.masked_fill(expand_as_right(reset, value), 0.0)
            tensordict_reset.set(out_key, value)
        return tensordict_reset
