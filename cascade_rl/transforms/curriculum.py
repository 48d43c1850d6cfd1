"""A reset-time curriculum over initial states (training only)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, expand_as_right
from torchrl.envs.transforms import Transform

from cascade_rl.transforms.inner_loop import deep_clone
from cascade_rl.transforms.tensor_part import TensorPart

__all__ = ["InitialStateCurriculum"]


class InitialStateCurriculum(Transform):
    """Pulls freshly reset states toward an anchor: ``s0 <- w·anchor + (1 - w)·s0``.

    With ``weight = 1`` every episode starts at the anchor, with ``weight = 0`` the env's own
    distribution is untouched. The training loop lowers ``weight`` over iterations (docs/spec.md
    §7: start near a point strictly inside the safe part of the goal ball, then release to the
    standard distribution). Only rows being reset are changed (``"_reset"`` mask). The pull acts
    on the env's state entry ``key`` (the outer state), and the observation is derived from it
    again with the env's :meth:`~cascade_rl.envs.CascadeEnvBase.observe`: put this transform
    first, directly on a :class:`~cascade_rl.envs.CascadeEnvBase`.

    Args:
        anchor (sequence of float): the state to pull toward, e.g. ``[8.925, 0, 9, 0]``.

    Keyword Args:
        weight (float): initial pull in ``[0, 1]``. Defaults to 0.
        key (NestedKey): the state entry. Defaults to ``"outer_state"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv
        >>> env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[2], seed=0),
        ...                      InitialStateCurriculum([8.925, 0.0, 9.0, 0.0], weight=1.0))
        >>> env.reset()["observation"]
        tensor([[8.9250, 0.0000, 9.0000, 0.0000],
                [8.9250, 0.0000, 9.0000, 0.0000]])
    """

    def __init__(self, anchor: Sequence[float], *, weight: float = 0.0,
                 key: NestedKey = "outer_state"):
        super().__init__(in_keys=[], out_keys=[])
        self.register_buffer("anchor", torch.as_tensor(anchor, dtype=torch.float32))
        self.key = key
        self.weight = weight

    def clone(self) -> InitialStateCurriculum:
        """An independent copy (the anchor is copied, not shared)."""
        return deep_clone(self)

    @property
    def weight(self) -> float:
        return self._weight

    @weight.setter
    def weight(self, value: float) -> None:
        value = float(value)
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"weight must be in [0, 1], got {value}")
        self._weight = value

    def _tensor_step(self, env) -> TensorPart:
        """Its part of the tensor step: none (it acts on resets, which ``env.reset`` runs)."""
        return TensorPart()

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        if self._weight == 0.0:
            return tensordict_reset
        state = tensordict_reset.get(self.key)
        pulled = self._weight * self.anchor.to(state.device) + (1.0 - self._weight) * state
        reset = tensordict.get("_reset", None) if tensordict is not None else None
        if reset is not None:
            pulled = torch.where(expand_as_right(reset.reshape(state.shape[:-1]), state),
                                 pulled, state)
        tensordict_reset.set(self.key, pulled)
        base = self.parent.base_env if self.parent is not None else None
        observe = getattr(base, "observe", None)
        if observe is None:
            raise TypeError("InitialStateCurriculum must sit on a CascadeEnvBase env (it derives "
                            f"the observation from the pulled state), got {type(base).__name__}")
        return observe(tensordict_reset)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict
