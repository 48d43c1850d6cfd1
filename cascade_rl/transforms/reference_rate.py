"""Low-pass filtered backward-difference rate of an inner-loop reference (``docs/spec.md`` §3)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, expand_as_right
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs.transforms import Transform

from cascade_rl.transforms.inner_loop import as_slice, deep_clone, take
from cascade_rl.transforms.tensor_part import TensorPart
from cascade_rl.validation import check_positive

__all__ = ["ReferenceRateFilter"]


class ReferenceRateFilter(Transform):
    r"""Estimates the rate of reference entries of the action with a first-order low-pass filter.

    For each selected entry ``r`` of the policy's action:

    .. math::

        \dot r^{raw}_t = (r_t - r_{t-1}) / \Delta t, \qquad
        \dot r^{est}_t = a_f \dot r^{est}_{t-1} + (1 - a_f) \dot r^{raw}_t, \qquad
        a_f = e^{-\Delta t / T_f}.

    At reset ``est_{-1} = 0`` and, with ``reset_mode="hold"`` (default), ``r_{-1} = r_0`` so
    ``raw_0 = 0``; with ``reset_mode="zero"``, ``r_{-1} = 0``.

    The filter state lives in the tensordict (state and observation specs), so it is per-env,
    honours partial resets and works in ``SerialEnv``/``ParallelEnv``:
    ``rate_key`` ``[*B, n]`` holds ``est_{t-1}`` at time t, ``prev_key`` ``[*B, n]`` holds
    ``r_{t-1}``, ``init_key`` ``[*B, 1]`` is ``True`` until the first step after a reset. On the
    inverse (policy -> env) path the transform writes ``est_t`` under ``estimate_key`` for the
    inner loop to read; it must therefore sit *outside* the inner loop (the loop raises a
    ``KeyError`` otherwise):
    ``Compose(InnerLoop(...), ReferenceRateFilter(...))`` (TorchRL applies inverse transforms
    from the last to the first).

    Args:
        index (sequence of int): which entries of the action are references (the quadrotor's
            ``theta*`` is entry 1).

    Keyword Args:
        dt (float): sampling time in s (the plant's).
        time_constant (float): filter time constant ``T_f`` in s.
        action_key (NestedKey): the policy's action. Defaults to ``"action"``.
        rate_key (NestedKey): carried state ``est_{t-1}`` (an observation). Defaults to
            ``"reference_rate"``.
        estimate_key (NestedKey): where ``est_t`` is written on the inverse path for the inner
            loop (transient, not an observation). Defaults to ``"reference_rate_estimate"``.
        prev_key (NestedKey): previous reference. Defaults to ``"reference_prev"``.
        init_key (NestedKey): first-step flag. Defaults to ``"reference_init"``.
        reset_mode (str): ``"hold"`` or ``"zero"`` (see above). Defaults to ``"hold"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv
        >>> env = TransformedEnv(ReducedQuadrotorEnv(batch_size=[2], seed=0),
        ...                      ReferenceRateFilter([1], dt=0.05, time_constant=0.1))
        >>> td = env.rollout(3)
        >>> td["next", "reference_rate"].shape
        torch.Size([2, 3, 1])
    """

    def __init__(
        self,
        index: Sequence[int],
        *,
        dt: float,
        time_constant: float,
        action_key: NestedKey = "action",
        rate_key: NestedKey = "reference_rate",
        estimate_key: NestedKey = "reference_rate_estimate",
        prev_key: NestedKey = "reference_prev",
        init_key: NestedKey = "reference_init",
        reset_mode: str = "hold",
    ):
        if reset_mode not in ("hold", "zero"):
            raise ValueError(f"reset_mode must be 'hold' or 'zero', got {reset_mode!r}")
        index = [int(i) for i in index]
        if not index:
            raise ValueError("index must name at least one action entry")
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=[action_key], out_keys_inv=[])
        self.index = index
        self.dt = float(check_positive("dt", dt))
        self.time_constant = float(check_positive("time_constant", time_constant))
        self.a_f = math.exp(-self.dt / self.time_constant)
        self.action_key, self.rate_key, self.estimate_key = action_key, rate_key, estimate_key
        self.prev_key, self.init_key = prev_key, init_key
        self.reset_mode = reset_mode
        self.register_buffer("_index", torch.tensor(index), persistent=False)
        self._slice = as_slice(index)
        self._bounds: tuple[torch.Tensor, torch.Tensor] | None = None

    def _state_keys(self):
        return (self.rate_key, self.prev_key, self.init_key)

    def clone(self) -> ReferenceRateFilter:
        """An independent copy that reads the bounds of the env it is put in (not this one's)."""
        copy = deep_clone(self)
        copy._bounds = None
        return copy

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key)
        if action.shape[-1] <= max(self.index):
            raise ValueError(f"action must have at least {max(self.index) + 1} entries (the "
                             f"reference filter reads entries {list(self.index)}), got shape "
                             f"{tuple(action.shape)}")
        if self._bounds is None and self.parent is not None:
            self._read_bounds(self.parent.full_action_spec[self.action_key])
        est, ref = self.filter_step(action, tensordict.get(self.prev_key),
                                    tensordict.get(self.rate_key), tensordict.get(self.init_key))
        # the inner loop reads est_t; _step carries est_t and r_t to "next"
        tensordict.set(self.estimate_key, est)
        tensordict.set(self.prev_key, ref)
        return tensordict

    def filter_step(self, action: torch.Tensor, prev: torch.Tensor, rate: torch.Tensor,
                    init: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The filter's arithmetic on tensors, no checks (what :meth:`_inv_call` and the tensor
        step :class:`~cascade_rl.envs.TensorStep` both run).

        Args:
            action (Tensor): the policy action ``[*B, n_a]``.
            prev (Tensor): ``r_{t-1}`` ``[*B, n]``.
            rate (Tensor): ``est_{t-1}`` ``[*B, n]``.
            init (Tensor): the first-step flag ``[*B, 1]`` (bool).

        Returns:
            ``(est_t, r_t)``, each ``[*B, n]``.
        """
        # a float64 action is cast to the filter's dtype, as the inner loop and the envs do
        if self._bounds is not None:  # the plant sees the clipped reference: so must the filter
            # (a view of the entries is enough: clamp makes the new tensor)
            ref = torch.clamp(take(action, self._slice, self._index).to(prev.dtype), *self._bounds)
        else:
            ref = action.index_select(-1, self._index).to(prev.dtype)
        if self.reset_mode == "hold":
            prev = torch.where(init, ref, prev)
        raw = (ref - prev) / self.dt
        est = self.a_f * rate + (1.0 - self.a_f) * raw
        return est, ref

    def _tensor_step(self, env) -> TensorPart | None:
        """Its part of the tensor step (:class:`~cascade_rl.transforms.tensor_part.TensorPart`):
        :meth:`filter_step` on the carried ``rate``/``prev``/``init``; provides the estimate."""
        if self.action_key != "action":
            return None
        if self._bounds is None:  # the bounds _inv_call would read (normal tensors, even when
            with torch.inference_mode(False):  # the step is built under inference_mode)
                self._read_bounds(env.full_action_spec[self.action_key].clone())

        def inverse(action, carry, inputs, new, out):
            est, ref = self.filter_step(action, carry[self.prev_key], carry[self.rate_key],
                                        carry[self.init_key])
            inputs[self.estimate_key] = est
            new[self.rate_key], new[self.prev_key] = est, ref
            new[self.init_key] = torch.zeros_like(carry[self.init_key])

        return TensorPart(carry_keys=(self.rate_key, self.prev_key, self.init_key),
                          provides=(self.estimate_key,), inverse=inverse)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        next_tensordict.set(self.rate_key, tensordict.get(self.estimate_key))
        next_tensordict.set(self.prev_key, tensordict.get(self.prev_key))
        next_tensordict.set(self.init_key, torch.zeros_like(tensordict.get(self.init_key)))
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        shape, device = tensordict_reset.batch_size, tensordict_reset.device
        n = len(self.index)
        fresh = {
            self.rate_key: torch.zeros((*shape, n), device=device),
            self.prev_key: torch.zeros((*shape, n), device=device),
            self.init_key: torch.ones((*shape, 1), dtype=torch.bool, device=device),
        }
        reset = tensordict.get("_reset", None)
        for key, value in fresh.items():
            current = tensordict.get(key, None)
            if reset is not None and current is not None:
                value = torch.where(expand_as_right(reset.reshape(shape), value), value, current)
            tensordict_reset.set(key, value)
        return tensordict_reset

    def _read_bounds(self, action_spec) -> None:
        """Caches the policy-side bounds of the reference entries (the inner loop clips to them)."""
        space = getattr(action_spec, "space", None)
        if hasattr(space, "low"):
            first = (0,) * (action_spec.ndim - 1)
            self._bounds = (space.low[first][self.index], space.high[first][self.index])

    def _specs(self, batch_shape, device) -> dict:
        n = len(self.index)
        return {
            self.rate_key: Unbounded((*batch_shape, n), device=device),
            self.prev_key: Unbounded((*batch_shape, n), device=device),
            self.init_key: Binary(1, (*batch_shape, 1), device=device, dtype=torch.bool),
        }

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for key, spec in self._specs(observation_spec.shape, observation_spec.device).items():
            observation_spec[key] = spec
        return observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        action = input_spec["full_action_spec", self.action_key]
        if max(self.index) >= action.shape[-1]:
            raise ValueError(
                f"index {self.index} out of range for an action of size {action.shape[-1]}"
            )
        self._read_bounds(action)
        if input_spec.get("full_state_spec", None) is None:
            input_spec["full_state_spec"] = Composite(
                shape=input_spec.shape, device=input_spec.device
            )
        for key, spec in self._specs(input_spec.shape, input_spec.device).items():
            input_spec["full_state_spec", key] = spec
        return input_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError(
            "ReferenceRateFilter carries state across steps and only runs inside an env "
            "(TransformedEnv.step/reset)."
        )
