"""The env step as a function of tensors: one physics for TorchRL's path and the fast path.

:class:`TensorStep` runs what ``env.step`` runs — the reference-rate filter, the inner loop and
the plant's transition, reward and cost, by calling the very functions the transforms and the
env call (:meth:`~cascade_rl.transforms.ReferenceRateFilter.filter_step`,
:meth:`~cascade_rl.transforms.InnerLoop.plant_action`,
:meth:`~cascade_rl.envs.CascadeEnvBase.step_tensors`) — on a dict of state tensors, without
TensorDicts, TorchRL's step bookkeeping or a host sync. With ``compile=True`` that function is
compiled with ``torch.compile(fullgraph=True)``.

Finite checks are deferred: each step returns one on-device flag ("a sum of this step's action,
plant action, next state and reward is not finite"); the caller accumulates it and checks it
once (:meth:`TensorStep.check_step` then names the key, the envs and the step, as
``env.step`` does, see ``docs/bad_input.md``).

Supported envs: a :class:`~cascade_rl.envs.CascadeEnvBase`, or one ``TransformedEnv`` over it
whose transforms are :class:`~cascade_rl.transforms.InnerLoop` (any controller),
:class:`~cascade_rl.transforms.ReferenceRateFilter`, :class:`~cascade_rl.transforms.CostSum`
(on ``"cost"``), :class:`~cascade_rl.transforms.InitialStateCurriculum` (reset only) and the
training-only :class:`~cascade_rl.transforms.LookaheadCost` and
:class:`~cascade_rl.transforms.GoalShaping` (on ``"outer_state"``, ``"cost"``, before any
``CostSum``), in an order ``env.step`` accepts. :func:`tensor_step` returns ``None`` for
anything else, and the callers then take TorchRL's ``env.step``.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torchrl.envs import Compose, EnvBase, TransformedEnv

from cascade_rl.envs.base import CascadeEnvBase
from cascade_rl.validation import check_action, check_finite

__all__ = ["TensorStep", "tensor_step"]


def _parts(env: EnvBase):
    """``(base, transforms)`` of a supported env, else ``None``."""
    from cascade_rl.transforms import (
        CostSum,
        GoalShaping,
        InitialStateCurriculum,
        InnerLoop,
        LookaheadCost,
        ReferenceRateFilter,
    )

    if isinstance(env, CascadeEnvBase):
        return env, []
    if not isinstance(env, TransformedEnv) or not isinstance(env.base_env, CascadeEnvBase):
        return None
    transforms = list(env.transform) if isinstance(env.transform, Compose) else [env.transform]
    kinds = (InnerLoop, ReferenceRateFilter, CostSum, InitialStateCurriculum, LookaheadCost,
             GoalShaping)
    summed = False
    for t in transforms:
        if isinstance(t, (LookaheadCost, GoalShaping)):
            if summed or t.state_key != "outer_state" or getattr(t, "cost_key", "cost") != "cost":
                return None  # a CostSum before it would sum the unshaped cost
        summed = summed or isinstance(t, CostSum)
        if type(t) not in kinds and not isinstance(t, (InnerLoop, ReferenceRateFilter)):
            return None
        if isinstance(t, CostSum) and list(t.in_keys) != ["cost"]:
            return None
        if isinstance(t, InitialStateCurriculum) and t.key != "outer_state":
            return None
    loops = [t for t in transforms if isinstance(t, InnerLoop)]
    if len(loops) > 1:
        return None
    # the inverse path runs last to first: every controller input must exist when the loop runs
    provided = set()
    for t in reversed(transforms):
        if isinstance(t, ReferenceRateFilter):
            if t.action_key != "action":
                return None
            provided.add(t.estimate_key)
        elif isinstance(t, InnerLoop):
            if t.action_key != "action" or any(k not in provided for k in t.controller_keys):
                return None
    return env.base_env, transforms


class TensorStep:
    """``env.step`` as ``(carry, action) -> (carry, outputs, nonfinite)`` on tensors.

    Args:
        env (EnvBase): a supported env (see the module doc; :func:`tensor_step` checks).

    Keyword Args:
        compile (bool): run the step through ``torch.compile(fullgraph=True)`` (compiled on the
            first call, again for a new batch shape). Process noise draws from the env's
            ``torch.Generator``, which Dynamo cannot trace: a noisy env's draws are made
            eagerly, outside the compiled step, in the same order (the same values as
            eager). Defaults to ``False``.

    Attributes:
        state_keys (tuple of str): the carry's keys: the env's state entries, the filter's
            and the controller's carried state and ``CostSum``'s running sums.
        output_keys (tuple of str): ``"reward"``, ``"cost"``, ``"observation"`` and, on a
            closed loop, the plant action and tracking error keys.

    Examples:
        >>> from cascade_rl.plants.quadrotor import make_closed_loop_env
        >>> env = make_closed_loop_env(3, seed=0)
        >>> step = TensorStep(env)
        >>> td = env.reset()
        >>> carry, out, bad = step(step.carry(td), torch.zeros(3, 2))
        >>> torch.equal(out["reward"], env.step(td.set("action", torch.zeros(3, 2)))["next",
        ...                                                                          "reward"])
        True
        >>> bool(bad)
        False
    """

    def __init__(self, env: EnvBase, *, compile: bool = False):
        from cascade_rl.transforms import (
            CostSum,
            GoalShaping,
            InnerLoop,
            LookaheadCost,
            ReferenceRateFilter,
        )

        parts = _parts(env)
        if parts is None:
            raise ValueError(f"TensorStep does not support this env ({type(env).__name__}): "
                             "use env.step")
        self.env = env
        self.base, transforms = parts
        self.filters = [t for t in reversed(transforms) if isinstance(t, ReferenceRateFilter)]
        self.loop = next((t for t in transforms if isinstance(t, InnerLoop)), None)
        self.sums = [t for t in transforms if isinstance(t, CostSum)]
        # (transform, shapes the cost?) in the Compose's order
        self.shapers = [(t, isinstance(t, LookaheadCost)) for t in transforms
                        if isinstance(t, (LookaheadCost, GoalShaping))]
        for f in self.filters:  # the filter clips to the policy-side bounds it reads from the env
            if f._bounds is None:  # (normal tensors, even when built under inference_mode)
                with torch.inference_mode(False):
                    f._read_bounds(env.full_action_spec[f.action_key].clone())
        keys = list(self.base.state_dims)
        for f in self.filters:
            keys += [f.rate_key, f.prev_key, f.init_key]
        if self.loop is not None and self.loop.state_size:
            keys.append(self.loop.controller_state_key)
        keys += [k for s in self.sums for k in s.out_keys]
        self.state_keys = tuple(keys)
        outputs = ["reward", "cost", "observation"]
        if self.loop is not None:
            outputs += [self.loop.plant_action_key, self.loop.tracking_error_key]
        self.output_keys = tuple(outputs)
        spec = env.full_action_spec["action"]
        self.action_shape, self.action_dtype = spec.shape, spec.dtype
        self.compiled = bool(compile)
        self._noise_shapes = None
        self._fn = self._step
        if self.compiled:
            self._fn = torch.compile(self._step, fullgraph=True, dynamic=False)

    # ------------------------------------------------------------------------------ carry
    def carry(self, td) -> dict[str, torch.Tensor]:
        """The carry of a (reset or ``"next"``) tensordict: its :attr:`state_keys` entries."""
        return {k: td.get(k) for k in self.state_keys}

    def checked_action(self, action: torch.Tensor) -> torch.Tensor:
        """The action in the spec's dtype after the shape check ``env.step`` makes (no finite
        check: that one is deferred)."""
        check_action(action, self.action_shape, self.base.device)
        return action if action.dtype == self.action_dtype else action.to(self.action_dtype)

    # ------------------------------------------------------------------------------- step
    def __call__(self, carry: Mapping[str, torch.Tensor], action: torch.Tensor):
        """One step: ``(next carry, outputs, nonfinite)``; ``nonfinite`` is a 0-dim bool tensor
        (no host sync). ``action`` must have the spec's shape and dtype
        (:meth:`checked_action`)."""
        if self.compiled and self.base._noisy:
            # the generator cannot be traced: the same draws, in the same order, made eagerly
            base = self.base
            if self._noise_shapes is None:
                base._noise_record = []
                try:  # eager, draws nothing: which shapes the transition asks for
                    self._step(dict(carry), action)
                    self._noise_shapes = list(base._noise_record)
                finally:
                    base._noise_record = None
            draws = [torch.randn(shape, generator=base.rng, device=base.device)
                     for shape in self._noise_shapes]
            return self._fn(dict(carry), action, draws)
        return self._fn(dict(carry), action)

    def _step(self, carry: dict, action: torch.Tensor, noise: list | None = None):
        if noise is not None:  # pre-drawn process noise, read by the env's _noise hook
            self.base._noise_draws = list(noise)
        total = action.sum()
        est = {}
        new = {}
        for f in self.filters:
            e, ref = f.filter_step(action, carry[f.prev_key], carry[f.rate_key],
                                   carry[f.init_key])
            est[f.estimate_key] = e
            new[f.rate_key], new[f.prev_key] = e, ref
            new[f.init_key] = torch.zeros_like(carry[f.init_key])
        out = {}
        plant = action
        if self.loop is not None:
            loop = self.loop
            cstate = carry[loop.controller_state_key] if loop.state_size else None
            plant, error, cstate = loop.plant_action(
                action, carry[loop.inner_state_key], [est[k] for k in loop.controller_keys],
                cstate)
            total = total + plant.sum()
            if loop.state_size:
                new[loop.controller_state_key] = cstate
            out[loop.plant_action_key], out[loop.tracking_error_key] = plant, error
        state = {k: carry[k] for k in self.base.state_dims}
        next_state, reward, cost = self.base.step_tensors(state, plant)
        for v in next_state.values():
            total = total + v.sum()
        total = total + reward.sum()
        new.update(next_state)
        for t, on_cost in self.shapers:  # in the Compose's order, as env.step applies them
            if on_cost:
                cost = t.shape_cost(next_state[t.state_key], cost)
            else:
                reward = t.shape_reward(next_state[t.state_key], reward)
        for s in self.sums:
            for k in s.out_keys:
                new[k] = carry[k] + cost
        out["reward"], out["cost"] = reward, cost
        out["observation"] = self.base._observe(next_state)
        if noise is not None:
            self.base._noise_draws = None
        return new, out, ~torch.isfinite(total)

    # ----------------------------------------------------------------------------- checks
    def check_step(self, carry: Mapping[str, torch.Tensor], action: torch.Tensor,
                   new: Mapping[str, torch.Tensor], out: Mapping[str, torch.Tensor],
                   step: int) -> None:
        """The checks ``env.step`` makes, on one step's tensors (eagerly, host syncs): raises
        the same ``ValueError`` (``non-finite action ...``, ``non-finite state 'k' after step
        ...``, ``non-finite reward after step ...``) with ``at step {step}`` appended."""
        try:
            check_finite("action", action)
            if self.loop is not None:
                check_finite("action", out[self.loop.plant_action_key])
            for k in self.base.state_dims:
                check_finite(f"state {k!r} after step", new[k])
            check_finite("reward after step", out["reward"])
        except ValueError as err:
            raise ValueError(f"{err} at step {step}") from None


def tensor_step(env: EnvBase, *, compile: bool = False) -> TensorStep | None:
    """A :class:`TensorStep` of ``env`` (cached on the env, one per ``compile`` value), or
    ``None`` when the env has parts it does not support (then use ``env.step``)."""
    if _parts(env) is None:
        return None
    cache = env.__dict__.setdefault("_tensor_steps", {})
    if compile not in cache:
        cache[compile] = TensorStep(env, compile=compile)
    return cache[compile]
