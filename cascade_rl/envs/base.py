"""A batch-locked, stateless TorchRL env skeleton for cascade plants.

Subclasses declare their state keys and action bounds and implement three hooks: sampling an
initial state, one transition, and the reward/cost of a post-step state. This class does the
TorchRL plumbing once: specs with the batch dims, partial resets through the ``"_reset"`` mask,
given initial states, a fixed horizon with truncation, seeding, and the finite-value checks.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from cascade_rl.validation import check_finite

__all__ = ["CascadeEnvBase"]


class CascadeEnvBase(EnvBase):
    """Batch-locked env whose whole state lives in the tensordict (like TorchRL's ``PendulumEnv``).

    Every state key is both an observation and a state entry, so ``SerialEnv``/``ParallelEnv``
    ship it to the workers and a rollout can be restarted from any of its rows. ``"step_count"``
    ``[*B, 1]`` counts steps since reset; ``truncated = done = step_count >= max_steps``;
    ``terminated`` is always ``False``.

    Reset semantics (``env.reset(td)``):

    - no tensordict, or one without state keys: every row is sampled with :meth:`_sample_state`;
    - a ``"_reset"`` mask ``[*B, 1]``: masked rows are sampled, the others keep their state;
    - state keys without a mask (e.g. ``TensorDict({"observation": S0}, batch_size)``): the env
      starts from them; absent state keys take :meth:`_sample_state`'s values.

    Args:
        state_dims (Mapping[str, int]): state key -> trailing size.
        action_low (Tensor): ``[n_a]`` lower action bound; out-of-bound actions are clipped.
        action_high (Tensor): ``[n_a]`` upper action bound.

    Keyword Args:
        batch_size (torch.Size or int or sequence of int): the batch shape ``B``. Defaults to 1.
        device (torch.device or str): Defaults to ``"cpu"``.
        max_steps (int): horizon T in steps. Defaults to 200.
        seed (int, optional): seeds the env's own generator.
    """

    batch_locked = True

    def __init__(
        self,
        state_dims: Mapping[str, int],
        action_low: torch.Tensor,
        action_high: torch.Tensor,
        *,
        batch_size: torch.Size | int | Sequence[int] = 1,
        device: torch.device | str = "cpu",
        max_steps: int = 200,
        seed: int | None = None,
    ):
        if isinstance(batch_size, int):
            batch_size = (batch_size,)
        batch_size = torch.Size(batch_size)
        if any(b < 1 for b in batch_size):
            raise ValueError(
                f"batch_size must be non-empty in every dim, got {tuple(batch_size)} (TorchRL "
                "cannot build bounded specs for an empty batch)"
            )
        if not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps must be an int >= 1, got {max_steps!r}")
        super().__init__(device=device, batch_size=batch_size)
        self.state_dims = dict(state_dims)
        self.max_steps = max_steps
        self.rng = torch.Generator(device=self.device)
        self._make_specs(action_low.to(self.device), action_high.to(self.device))
        self.set_seed(torch.empty((), dtype=torch.int64).random_().item() if seed is None else seed)

    # ----------------------------------------------------------------- hooks for subclasses
    def _sample_state(self, shape: torch.Size) -> dict[str, torch.Tensor]:
        """Initial state for a batch of shape ``shape``: state key -> ``[*shape, dim]``."""
        raise NotImplementedError

    def _transition(
        self, state: dict[str, torch.Tensor], action: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Next state from the current state and a clipped, finite action ``[*B, n_a]``."""
        raise NotImplementedError

    def _reward_cost(
        self, next_state: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Reward and cost ``[*B, 1]`` of a post-step state."""
        raise NotImplementedError

    # ----------------------------------------------------------------------------- specs
    def _make_specs(self, low: torch.Tensor, high: torch.Tensor) -> None:
        b = self.batch_size
        states = {k: Unbounded((*b, d), device=self.device) for k, d in self.state_dims.items()}
        step_count = Bounded(
            0, torch.iinfo(torch.int64).max, (*b, 1), dtype=torch.int64, device=self.device
        )
        self.observation_spec = Composite(
            **states, step_count=step_count, shape=b, device=self.device
        )
        self.state_spec = self.observation_spec.clone()
        self.action_spec = Bounded(
            low.expand(*b, -1).clone(), high.expand(*b, -1).clone(), device=self.device
        )
        self.reward_spec = Composite(
            reward=Unbounded((*b, 1), device=self.device),
            cost=Unbounded((*b, 1), device=self.device),
            shape=b,
            device=self.device,
        )
        done = Categorical(2, (*b, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=done, terminated=done.clone(), truncated=done.clone(), shape=b, device=self.device
        )
        self._action_low, self._action_high = low, high

    # ----------------------------------------------------------------------------- seeding
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = torch.empty((), dtype=torch.int64).random_().item()
        self.rng.manual_seed(int(seed))

    # ---------------------------------------------------------------------------- reset/step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        b = self.batch_size
        state = self._sample_state(b)
        step_count = torch.zeros((*b, 1), dtype=torch.int64, device=self.device)
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is not None:
            mask = reset.reshape(*b, 1)
            for key in state:
                current = tensordict.get(key, None)
                if current is not None:
                    state[key] = torch.where(mask, state[key], current)
            current = tensordict.get("step_count", None)
            if current is not None:
                step_count = torch.where(mask, step_count, current)
        elif tensordict is not None:
            for key in state:
                given = tensordict.get(key, None)
                if given is not None:
                    given = given.to(self.device, state[key].dtype)
                    if given.shape != state[key].shape:
                        raise ValueError(
                            f"initial {key!r} must have shape {tuple(state[key].shape)}, "
                            f"got {tuple(given.shape)}"
                        )
                    check_finite(f"initial state {key!r}", given)
                    state[key] = given
        false = torch.zeros((*b, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {
                **state,
                "step_count": step_count,
                "done": false,
                "terminated": false.clone(),
                "truncated": false.clone(),
            },
            batch_size=b,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        check_finite("action", action)
        action = torch.clamp(action, self._action_low, self._action_high)
        state = {k: tensordict.get(k) for k in self.state_dims}
        next_state = self._transition(state, action)
        for key, value in next_state.items():
            check_finite(f"state {key!r} after step", value)
        reward, cost = self._reward_cost(next_state)
        check_finite("reward after step", reward)
        step_count = tensordict.get("step_count") + 1
        truncated = step_count >= self.max_steps
        return TensorDict(
            {
                **next_state,
                "step_count": step_count,
                "reward": reward,
                "cost": cost,
                "done": truncated,
                "terminated": torch.zeros_like(truncated),
                "truncated": truncated.clone(),
            },
            batch_size=self.batch_size,
            device=self.device,
        )
