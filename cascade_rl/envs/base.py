"""A batch-locked, stateless TorchRL env skeleton for cascade plants.

Subclasses declare their state keys and action bounds and implement three hooks: sampling an
initial state, one transition, and the reward/cost of a post-step state. This class does the
TorchRL plumbing once: specs with the batch dims, partial resets through the ``"_reset"`` mask,
given initial states, a fixed horizon with truncation, seeding, per-env parameters, process
noise and the finite-value checks.

State is not observation (``docs/envs.md``): the physical state lives under keys the env owns
(``"outer_state"``, ``"inner_state"``, ...), which are state entries and outputs; the env
derives ``"observation"`` from them (a copy, never read back). Any transform that rewrites
``"observation"`` therefore changes only what the policy sees.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import fields, is_dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from cascade_rl.validation import (
    all_finite_sum,
    check_action,
    check_broadcasts,
    check_device,
    check_finite,
    check_positive,
)

__all__ = ["CascadeEnvBase", "OUTER_STATE", "INNER_STATE"]

#: Key of the outer (slow) state, ``[*B, n_outer]``.
OUTER_STATE = "outer_state"
#: Key of the inner (fast) state of a full-order plant, ``[*B, n_inner]``.
INNER_STATE = "inner_state"


def _batch(batch_size) -> torch.Size:
    if isinstance(batch_size, int) and not isinstance(batch_size, bool):
        batch_size = (batch_size,)
    try:
        return torch.Size(batch_size)
    except (TypeError, ValueError):
        raise ValueError(f"batch_size must be an int or a sequence of ints, got "
                         f"{type(batch_size).__name__} {batch_size!r}") from None


class CascadeEnvBase(EnvBase):
    """Batch-locked env whose whole state lives in the tensordict (like TorchRL's ``PendulumEnv``).

    Keys (batch shape ``B``): every entry of ``state_dims`` (e.g. ``"outer_state"``) is a state
    entry and an output; ``"observation"`` ``[*B, n_obs]`` is derived from the state by
    :meth:`_observe` (by default a copy of ``"outer_state"``) and never read by the env;
    ``"step_count"`` ``[*B, 1]`` counts steps since reset; ``("next", "reward")`` is the only
    reward entry (``env.reward_key == "reward"``); ``("next", "cost")`` ``[*B, 1]`` is the
    safety cost, an output (0 at reset; sum it per episode with
    :class:`~cascade_rl.transforms.CostSum`); ``truncated = done = step_count >= max_steps``;
    ``terminated`` is always ``False``.

    Reset semantics (``env.reset(td)``):

    - no tensordict, or one without state keys: every row is sampled with :meth:`_sample_state`;
    - a ``"_reset"`` mask ``[*B, 1]``: masked rows are sampled, the others keep their state;
    - state keys without a mask (e.g. ``TensorDict({"outer_state": S0}, batch_size)``): the env
      starts from them; absent state keys take :meth:`_sample_state`'s values.

    Args:
        state_dims (Mapping[str, int]): state key -> trailing size; must hold ``"outer_state"``.
        action_low (Tensor): ``[n_a]`` lower action bound; out-of-bound actions are clipped.
        action_high (Tensor): ``[n_a]`` upper action bound.

    Keyword Args:
        params (dataclass, optional): physical parameters, each field a tensor broadcastable
            to ``B`` (checked here) with a ``to(device)`` method; ``params.noise_std`` (if any)
            scales the process noise of :meth:`_noise`.
        cost_margin (float): training-only tightening of the safe set (>= 0). Defaults to 0.
        obs_dim (int, optional): size of ``"observation"``. Defaults to the outer state's.
        batch_size (torch.Size or int or sequence of int): the batch shape ``B``. Defaults to 1.
        device (torch.device or str): Defaults to ``"cpu"``.
        max_steps (int): horizon T in steps. Defaults to 200.
        seed (int, optional): seeds the env's own generator.
    """

    batch_locked = True
    #: set by :class:`~cascade_rl.envs.TensorStep` around a compiled step (see :meth:`_noise`)
    _noise_draws: list | None = None
    _noise_record: list | None = None

    def __init__(
        self,
        state_dims: Mapping[str, int],
        action_low: torch.Tensor,
        action_high: torch.Tensor,
        *,
        params=None,
        cost_margin: float = 0.0,
        obs_dim: int | None = None,
        batch_size: torch.Size | int | Sequence[int] = 1,
        device: torch.device | str = "cpu",
        max_steps: int = 200,
        seed: int | None = None,
    ):
        batch_size = _batch(batch_size)
        if any(not isinstance(b, int) for b in batch_size) or any(b < 1 for b in batch_size):
            raise ValueError(
                f"batch_size must be non-empty in every dim, got {tuple(batch_size)} (TorchRL "
                "cannot build bounded specs for an empty batch)"
            )
        device = check_device(device)
        if not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps must be an int >= 1, got {max_steps!r}")
        if OUTER_STATE not in state_dims:
            raise ValueError(f"state_dims must hold {OUTER_STATE!r}, got {list(state_dims)}")
        if params is not None:
            self._check_params(params, batch_size)
            params = params.to(device)
        self.params = params
        std = getattr(params, "noise_std", None)
        self._noisy = std is not None and bool((std > 0).any())  # once, not a sync per step
        self.cost_margin = float(check_positive("cost_margin", cost_margin, allow_zero=True))
        super().__init__(device=device, batch_size=batch_size)
        self.state_dims = dict(state_dims)
        self.obs_dim = int(obs_dim or self.state_dims[OUTER_STATE])
        self.max_steps = max_steps
        self.rng = torch.Generator(device=self.device)
        self._make_specs(action_low.to(self.device), action_high.to(self.device))
        self.set_seed(torch.empty((), dtype=torch.int64).random_().item() if seed is None else seed)

    @staticmethod
    def _check_params(params, batch: torch.Size) -> None:
        if not is_dataclass(params):
            raise ValueError(f"params must be a dataclass of tensors, got {type(params).__name__}")
        for f in fields(params):
            value = getattr(params, f.name)
            if isinstance(value, torch.Tensor):
                check_broadcasts(f"params.{f.name}", value.shape, batch)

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

    def _observe(self, state: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """What the policy sees, ``[*B, obs_dim]``: a copy of the outer state by default."""
        return state[OUTER_STATE].clone()

    def _noise(self, shape: torch.Size, n: int) -> torch.Tensor | None:
        """Standard-normal draws ``[*shape, n]`` from the env's generator, or ``None`` when
        ``params.noise_std`` is 0 everywhere (deterministic dynamics)."""
        if not self._noisy:
            return None
        if self._noise_record is not None:  # TensorStep asks which draws a step makes
            self._noise_record.append((*shape, n))
            return torch.zeros((*shape, n), device=self.device)
        if self._noise_draws:  # a compiled TensorStep drew them eagerly, in this order
            return self._noise_draws.pop(0)
        return torch.randn((*shape, n), generator=self.rng, device=self.device)

    def observe(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``"observation"`` derived from the state entries of ``tensordict``.

        For transforms that change the state at reset (e.g.
        :class:`~cascade_rl.transforms.InitialStateCurriculum`).
        """
        state = {k: tensordict.get(k) for k in self.state_dims}
        tensordict.set("observation", self._observe(state))
        return tensordict

    # ----------------------------------------------------------------------------- specs
    def _make_specs(self, low: torch.Tensor, high: torch.Tensor) -> None:
        b, dev = self.batch_size, self.device
        states = {k: Unbounded((*b, d), device=dev) for k, d in self.state_dims.items()}
        step_count = Bounded(0, torch.iinfo(torch.int64).max, (*b, 1), dtype=torch.int64,
                             device=dev)
        self.observation_spec = Composite(
            observation=Unbounded((*b, self.obs_dim), device=dev),
            cost=Unbounded((*b, 1), device=dev),
            **states, step_count=step_count, shape=b, device=dev,
        )
        self.state_spec = Composite(**states, step_count=step_count.clone(), shape=b, device=dev)
        self.action_spec = Bounded(low.expand(*b, -1).clone(), high.expand(*b, -1).clone(),
                                   device=dev)
        self.reward_spec = Unbounded((*b, 1), device=dev)
        done = Categorical(2, (*b, 1), dtype=torch.bool, device=dev)
        self.done_spec = Composite(done=done, terminated=done.clone(), truncated=done.clone(),
                                   shape=b, device=dev)
        self._action_low, self._action_high = low, high
        self._action_shape = torch.Size((*b, low.shape[-1]))

    def _checked_action(self, action: torch.Tensor | None) -> torch.Tensor:
        """The action as the spec's dtype (a float64 action is cast), after presence, dtype
        (real floating point: not complex, int or bool), device, shape and finite checks
        (``ValueError`` naming what is wrong, or the env rows)."""
        check_action(action, self._action_shape, self.device)
        if action.dtype != self._action_low.dtype:
            action = action.to(self._action_low.dtype)
        check_finite("action", action)
        return action

    def _checked_mask(self, reset) -> torch.Tensor:
        """The ``"_reset"`` mask as ``[*B, 1]`` after dtype (bool), shape (``[*B]`` or
        ``[*B, 1]``) and device checks (``ValueError`` naming what is wrong)."""
        b = self.batch_size
        if not isinstance(reset, torch.Tensor) or reset.dtype != torch.bool:
            what = reset.dtype if isinstance(reset, torch.Tensor) else type(reset).__name__
            raise ValueError(f"the \"_reset\" mask must be a bool tensor {(*b, 1)}, got {what}")
        if reset.shape not in (b, torch.Size((*b, 1))):
            raise ValueError(f"the \"_reset\" mask must have shape {(*b, 1)} (or {tuple(b)}), "
                             f"got {tuple(reset.shape)}")
        if reset.device != self.device:
            raise ValueError(f"the \"_reset\" mask is on device {reset.device}, the env runs on "
                             f"{self.device}")
        return reset.reshape(*b, 1)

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
            mask = self._checked_mask(reset)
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
                    if not isinstance(given, torch.Tensor) or given.is_complex():
                        what = given.dtype if isinstance(given, torch.Tensor) else type(given)
                        raise ValueError(f"initial {key!r} must be a real tensor, got {what}")
                    given = given.to(self.device, state[key].dtype)
                    if given.shape != state[key].shape:
                        raise ValueError(
                            f"initial {key!r} must have shape {tuple(state[key].shape)}, "
                            f"got {tuple(given.shape)}"
                        )
                    state[key] = given
        for key, value in state.items():
            check_finite(f"initial state {key!r}", value)
        false = torch.zeros((*b, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {
                **state,
                "observation": self._observe(state),
                "cost": torch.zeros((*b, 1), device=self.device),
                "step_count": step_count,
                "done": false,
                "terminated": false.clone(),
                "truncated": false.clone(),
            },
            batch_size=b,
            device=self.device,
        )

    def step_tensors(
        self, state: Mapping[str, torch.Tensor], action: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        """One transition on tensors, no checks and no TensorDict: the action clipped to the
        bounds, :meth:`_transition`, :meth:`_reward_cost`. What :meth:`_step` runs after its
        checks, and what :class:`~cascade_rl.envs.TensorStep` (the compilable step) calls.

        Args:
            state (Mapping[str, Tensor]): every key of ``state_dims``.
            action (Tensor): ``[*B, n_a]`` in the spec's dtype.

        Returns:
            ``(next_state, reward [*B, 1], cost [*B, 1])``.
        """
        action = torch.clamp(action, self._action_low, self._action_high)
        next_state = self._transition(dict(state), action)
        reward, cost = self._reward_cost(next_state)
        return next_state, reward, cost

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._checked_action(tensordict.get("action", None))
        state = {k: tensordict.get(k) for k in self.state_dims}
        for key, value in state.items():  # a dtype test, no sync: a complex state is refused
            if value.is_complex():
                raise ValueError(f"state {key!r} must be real, got {value.dtype}")
        next_state, reward, cost = self.step_tensors(state, action)
        if not all_finite_sum(*next_state.values(), reward):  # one test; on failure, name it
            for key, value in next_state.items():
                check_finite(f"state {key!r} after step", value)
            check_finite("reward after step", reward)
        step_count = tensordict.get("step_count") + 1
        truncated = step_count >= self.max_steps
        return TensorDict(
            {
                **next_state,
                "observation": self._observe(next_state),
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
