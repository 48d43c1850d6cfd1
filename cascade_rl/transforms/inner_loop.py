"""Inner-loop controllers as TorchRL action transforms: a reduced-order policy drives a full plant.

:class:`InnerLoop` is plant-agnostic. It is told which entries of the policy's (reduced-order)
action are inner-state references, which tensordict key holds the plant's inner state, and a
controller ``u = K(r, x, *extras)``; on the inverse path it turns the policy action into the
plant action, and it presents the reduced action spec to the policy. The laws
(:class:`~cascade_rl.transforms.PDController`, :class:`~cascade_rl.transforms.PIController`) are
:class:`~cascade_rl.transforms.InnerLoopController` subclasses with named gains; a law may carry
a state of its own (an integrator), which the loop keeps in the tensordict.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, expand_as_right
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform

from cascade_rl.transforms.controller import InnerLoopController
from cascade_rl.transforms.tensor_part import TensorPart
from cascade_rl.validation import check_finite

__all__ = ["InnerLoop", "deep_clone"]


class InnerLoop(Transform):
    """Closes an inner loop around a full-order plant so that a reduced-order policy can drive it.

    The policy's action ``a`` (``[*B, n_a]``, the reduced model's action) splits into reference
    entries ``r = a[..., reference_index]`` and feed-through entries (all others, in order). The
    plant action ``[*B, n_u]`` gets ``K(r, x, *extras)`` at ``control_index`` and
    ``feedthrough + feedthrough_offset`` at its remaining entries, where ``x`` is the plant's
    inner state and ``extras`` are read from ``controller_keys`` (e.g. a reference rate written
    by :class:`~cascade_rl.transforms.ReferenceRateFilter`, which must then sit outside this
    transform in a ``Compose``). The policy action is clipped to ``action_spec`` first, exactly
    as the reduced env clips it.

    Two observations are written for analysis: ``plant_action_key`` (the applied ``u``,
    ``[*B, n_u]``) and ``tracking_error_key`` (``|x[..., tracked_index] - r|`` at the state where
    ``r`` is issued, ``[*B, n_ref]``).

    Controller state: a controller with an attribute ``state_size = k > 0`` (e.g. an integrator)
    is called as ``u, s_t = controller(r, x, s_{t-1}, *extras)``. The loop keeps ``s`` under
    ``controller_state_key`` (``[*B, k]``, an observation and a state entry, so it is per-env and
    travels through ``SerialEnv``/``ParallelEnv``): ``s_{t-1}`` at the root of step t, ``s_t``
    under ``"next"``; zeros after a reset (masked rows only on a partial reset). Without
    ``state_size`` (or with 0) the controller is stateless and no key is added.

    Args:
        controller (InnerLoopController): ``u = controller(r, x, *extras)``,
            ``[*B, len(control_index)]``; its named gains are the loop's (:attr:`gains`).
        action_spec (Bounded): the reduced-order action spec the policy sees, shape ``[*B, n_a]``.

    Keyword Args:
        reference_index (sequence of int): reference entries of the policy action.
        control_index (sequence of int): plant-action entries the controller drives.
        tracked_index (sequence of int): inner-state entries compared with the references.
        feedthrough_offset (float or Tensor): added to the feed-through entries. Defaults to 0.
        inner_state_key (NestedKey): Defaults to ``"inner_state"``.
        controller_keys (sequence of NestedKey): extra controller inputs. Defaults to ``()``.
        action_key (NestedKey): Defaults to ``"action"``.
        plant_action_key (NestedKey): Defaults to ``"plant_action"``.
        tracking_error_key (NestedKey): Defaults to ``"tracking_error"``.
        controller_state_key (NestedKey): the controller's carried state, if it has one.
            Defaults to ``"controller_state"``.
        controller_state_update_key (NestedKey): where ``s_t`` is written on the inverse path
            (transient, not an observation). Defaults to ``"controller_state_update"``.
    """

    def __init__(
        self,
        controller: InnerLoopController,
        action_spec: TensorSpec,
        *,
        reference_index: Sequence[int],
        control_index: Sequence[int],
        tracked_index: Sequence[int],
        feedthrough_offset: float | torch.Tensor = 0.0,
        inner_state_key: NestedKey = "inner_state",
        controller_keys: Sequence[NestedKey] = (),
        action_key: NestedKey = "action",
        plant_action_key: NestedKey = "plant_action",
        tracking_error_key: NestedKey = "tracking_error",
        controller_state_key: NestedKey = "controller_state",
        controller_state_update_key: NestedKey = "controller_state_update",
    ):
        if not isinstance(action_spec, Bounded):
            raise ValueError(
                f"action_spec must be a Bounded spec, got {type(action_spec).__name__}"
            )
        n_a = action_spec.shape[-1]
        reference_index, control_index = list(reference_index), list(control_index)
        if len(tracked_index) != len(reference_index):
            raise ValueError("tracked_index and reference_index must have the same length")
        if not reference_index or max(reference_index) >= n_a or min(reference_index) < 0:
            raise ValueError(f"reference_index {reference_index} out of range for n_a={n_a}")
        super().__init__(
            in_keys=[], out_keys=[], in_keys_inv=[action_key], out_keys_inv=[action_key]
        )
        self.controller = controller
        self.reduced_action_spec = action_spec
        self.reference_index, self.control_index = reference_index, control_index
        self.tracked_index = list(tracked_index)
        self.feedthrough_index = [i for i in range(n_a) if i not in reference_index]
        self.n_plant = len(self.feedthrough_index) + len(control_index)
        if sorted(control_index) != sorted(set(control_index)) or (
            control_index and max(control_index) >= self.n_plant
        ):
            raise ValueError(
                f"control_index {control_index} invalid for a plant action of size {self.n_plant}"
            )
        self.plant_feed_index = [i for i in range(self.n_plant) if i not in control_index]
        self.register_buffer(
            "feedthrough_offset",
            torch.as_tensor(feedthrough_offset, dtype=torch.get_default_dtype()),
        )
        self.inner_state_key, self.controller_keys = inner_state_key, list(controller_keys)
        self.action_key = action_key
        self.plant_action_key, self.tracking_error_key = plant_action_key, tracking_error_key
        self.register_buffer("_low", action_spec.space.low.reshape(-1, n_a)[0].clone(),
                             persistent=False)
        self.register_buffer("_high", action_spec.space.high.reshape(-1, n_a)[0].clone(),
                             persistent=False)
        # index tensors of the hot path (index_select, not list indexing)
        order = self.control_index + self.plant_feed_index
        for name, idx in (("_ref_idx", self.reference_index), ("_feed_idx", self.feedthrough_index),
                          ("_tracked_idx", self.tracked_index),
                          ("_assemble", sorted(range(len(order)), key=order.__getitem__))):
            self.register_buffer(name, torch.tensor(idx, dtype=torch.long), persistent=False)
        # the same entries as plain slices (views, cheaper than index_select) where they are
        # contiguous ascending runs; None where not
        self._ref_sl, self._feed_sl, self._tracked_sl, self._ctrl_sl, self._pfeed_sl = map(
            as_slice, (self.reference_index, self.feedthrough_index, self.tracked_index,
                       self.control_index, self.plant_feed_index))
        self.state_size = int(getattr(controller, "state_size", 0))
        if self.state_size < 0:
            raise ValueError(f"controller.state_size must be >= 0, got {self.state_size}")
        self.controller_state_key = controller_state_key
        self.controller_state_update_key = controller_state_update_key

    # ------------------------------------------------------------------------------ gains
    @property
    def gain_names(self) -> tuple[str, ...]:
        """The controller's gain names, e.g. ``("omega_n", "zeta")``."""
        return tuple(getattr(self.controller, "gain_names", ()))

    @property
    def gains(self) -> dict[str, torch.Tensor]:
        """The controller's gains, name -> tensor (scalar or ``[*B]``)."""
        return dict(self.controller.gains)

    def set_gains(self, gains: Mapping | None = None, /, **kwargs) -> None:
        """Replaces gains by name (validated), e.g. ``loop.set_gains(omega_n=w, zeta=z)``."""
        self.controller.set_gains(gains, **kwargs)

    def clone(self) -> InnerLoop:
        """An independent copy: gains, offsets and the controller are copied, not shared."""
        return deep_clone(self)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key)
        if action.shape[-1:] != self._low.shape:
            raise ValueError(f"action must have {self._low.shape[0]} entries (the reduced action "
                             f"spec's), got shape {tuple(action.shape)}")
        if action.dtype != self._low.dtype:  # a float64 action is cast, as the envs do
            action = action.to(self._low.dtype)
        check_finite("action", action)
        x = tensordict.get(self.inner_state_key)
        extras = [tensordict.get(k, None) for k in self.controller_keys]
        for key, value in zip(self.controller_keys, extras):
            if value is None:
                raise KeyError(
                    f"InnerLoop needs {key!r} for its controller; if a ReferenceRateFilter "
                    "provides it, put the filter after the inner loop in the Compose (inverse "
                    "transforms run last to first)"
                )
        state = tensordict.get(self.controller_state_key) if self.state_size else None
        plant, error, state = self.plant_action(action, x, extras, state)
        if self.state_size:
            tensordict.set(self.controller_state_update_key, state)  # _step carries it to "next"
        tensordict.set(self.action_key, plant)
        tensordict.set(self.plant_action_key, plant)
        tensordict.set(self.tracking_error_key, error)
        return tensordict

    def plant_action(self, action: torch.Tensor, inner_state: torch.Tensor,
                     extras: Sequence[torch.Tensor] = (),
                     controller_state: torch.Tensor | None = None):
        """The loop's arithmetic on tensors, no checks (what :meth:`_inv_call` and the
        tensor step :class:`~cascade_rl.envs.TensorStep` both run).

        Args:
            action (Tensor): the policy action ``[*B, n_a]`` in the spec's dtype (unclipped).
            inner_state (Tensor): ``x``, ``[*B, m]``.
            extras (sequence of Tensor): the ``controller_keys`` values, in order.
            controller_state (Tensor, optional): ``s_{t-1}`` of a stateful controller.

        Returns:
            ``(plant_action [*B, n_u], tracking_error [*B, n_ref], s_t or None)``.
        """
        action = torch.clamp(action, self._low, self._high)
        ref = take(action, self._ref_sl, self._ref_idx)
        x = inner_state
        state = None
        if self.state_size:
            u, state = self.controller(ref, x, controller_state, *extras)
        else:
            u = self.controller(ref, x, *extras)
        feed = take(action, self._feed_sl, self._feed_idx) + self.feedthrough_offset
        # [u, feed-through] in the plant action's order
        if self._ctrl_sl is not None and self._pfeed_sl is not None and u.shape[:-1] == \
                feed.shape[:-1] and not torch.compiler.is_compiling():
            # two column copies into one new tensor (what cat would copy)
            plant = torch.empty((*u.shape[:-1], self.n_plant),
                                dtype=torch.promote_types(u.dtype, feed.dtype), device=u.device)
            plant[..., self._ctrl_sl].copy_(u)
            plant[..., self._pfeed_sl].copy_(feed)
        else:
            plant = torch.cat((u, feed), -1).index_select(-1, self._assemble)
        return plant, (take(x, self._tracked_sl, self._tracked_idx) - ref).abs(), state

    def _tensor_step(self, env) -> TensorPart | None:
        """Its part of the tensor step (:class:`~cascade_rl.transforms.tensor_part.TensorPart`):
        :meth:`plant_action` on the carried inner state (and controller state); the plant
        action replaces the action on its way to the env."""
        if self.action_key != "action":
            return None

        def inverse(action, carry, inputs, new, out):
            cstate = carry[self.controller_state_key] if self.state_size else None
            plant, error, cstate = self.plant_action(
                action, carry[self.inner_state_key], [inputs[k] for k in self.controller_keys],
                cstate)
            if self.state_size:
                new[self.controller_state_key] = cstate
            out[self.plant_action_key], out[self.tracking_error_key] = plant, error
            return plant

        return TensorPart(
            carry_keys=(self.controller_state_key,) if self.state_size else (),
            needs=tuple(self.controller_keys),
            output_keys=(self.plant_action_key, self.tracking_error_key),
            action_outputs=(self.plant_action_key,), inverse=inverse)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        next_tensordict.set(self.plant_action_key, tensordict.get(self.plant_action_key))
        next_tensordict.set(self.tracking_error_key, tensordict.get(self.tracking_error_key))
        if self.state_size:
            next_tensordict.set(
                self.controller_state_key, tensordict.get(self.controller_state_update_key)
            )
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        shape, device = tensordict_reset.batch_size, tensordict_reset.device
        tensordict_reset.set(
            self.plant_action_key, torch.zeros((*shape, self.n_plant), device=device)
        )
        tensordict_reset.set(
            self.tracking_error_key,
            torch.zeros((*shape, len(self.reference_index)), device=device),
        )
        if self.state_size:
            fresh = torch.zeros((*shape, self.state_size), device=device)
            source = tensordict if tensordict is not None else tensordict_reset.empty()
            reset = source.get("_reset", None)
            current = source.get(self.controller_state_key, None)
            if reset is not None and current is not None:
                fresh = torch.where(expand_as_right(reset.reshape(shape), fresh), fresh, current)
            tensordict_reset.set(self.controller_state_key, fresh)
        return tensordict_reset

    def transform_action_spec(self, action_spec: TensorSpec) -> TensorSpec:
        if isinstance(action_spec, Composite):
            action_spec = action_spec.clone()
            action_spec[self.action_key] = self.transform_action_spec(action_spec[self.action_key])
            return action_spec
        if action_spec.shape[-1] != self.n_plant:
            raise ValueError(
                f"the plant's action has {action_spec.shape[-1]} entries but the inner loop "
                f"produces {self.n_plant}"
            )
        return Bounded(
            self._low.to(action_spec.device).expand(action_spec.shape).clone(),
            self._high.to(action_spec.device).expand(action_spec.shape).clone(),
            device=action_spec.device,
        )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape, device = observation_spec.shape, observation_spec.device
        observation_spec[self.plant_action_key] = Unbounded((*shape, self.n_plant), device=device)
        observation_spec[self.tracking_error_key] = Unbounded(
            (*shape, len(self.reference_index)), device=device
        )
        if self.state_size:
            observation_spec[self.controller_state_key] = Unbounded(
                (*shape, self.state_size), device=device
            )
        return observation_spec

    def transform_state_spec(self, state_spec: Composite) -> Composite:
        if not self.state_size:
            return state_spec
        shape, device = state_spec.shape, state_spec.device
        state_spec[self.controller_state_key] = Unbounded((*shape, self.state_size), device=device)
        return state_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        if self.state_size and input_spec.get("full_state_spec", None) is None:
            input_spec = input_spec.clone()
            input_spec["full_state_spec"] = Composite(
                shape=input_spec.shape, device=input_spec.device
            )
        return super().transform_input_spec(input_spec)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError("InnerLoop reads the plant state: it only runs inside an env.")


def as_slice(index: Sequence[int]) -> slice | None:
    """``slice(a, a + n)`` if ``index`` is the run ``[a, a+1, ..., a+n-1]`` (n >= 1), else None."""
    index = list(index)
    if index and index == list(range(index[0], index[0] + len(index))) and index[0] >= 0:
        return slice(index[0], index[0] + len(index))
    return None


def take(x: torch.Tensor, sl: slice | None, index: torch.Tensor) -> torch.Tensor:
    """``x[..., index]`` along the last dim: a view through ``sl`` if given, else a copy."""
    return x[..., sl] if sl is not None else x.index_select(-1, index)


def deep_clone(transform: Transform) -> Transform:
    """``copy.deepcopy`` of a transform detached from its env (TorchRL's ``clone`` is shallow:
    child modules and buffers would be shared with the original)."""
    saved = {k: transform.__dict__.get(k) for k in ("_parent", "_container")}
    try:
        for k in saved:
            transform.__dict__[k] = None
        return copy.deepcopy(transform)
    finally:
        transform.__dict__.update(saved)
