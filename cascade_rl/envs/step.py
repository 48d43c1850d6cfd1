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

Supported envs: a :class:`~cascade_rl.envs.CascadeEnvBase`, or a ``TransformedEnv`` over it
(nested ones run as one ``Compose``, inner transforms first) whose transforms each have a tensor
step of their own (``_tensor_step(env)`` returning a
:class:`~cascade_rl.transforms.tensor_part.TensorPart`: the inner loops, the reference-rate
filter, ``CostSum``, the curriculum and the training-only shaping define one) or are stock
TorchRL observation transforms (:class:`~torchrl.envs.ObservationNorm`,
:class:`~torchrl.envs.VecNorm` and ``VecNormV2`` with its statistics in the transform, each in
place on observation outputs): those run through TorchRL itself (their ``_step``, as
``env.step`` runs them) after the tensor step, eagerly, on a small TensorDict of the
observations. :func:`tensor_step` returns ``None`` for anything else (another transform, a
part whose inputs no later transform provides), and the callers then take TorchRL's
``env.step``.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from tensordict import TensorDict
from torchrl.envs import Compose, EnvBase, ObservationNorm, TransformedEnv, VecNorm, VecNormV2

from cascade_rl.envs.base import CascadeEnvBase
from cascade_rl.validation import check_action, check_finite

__all__ = ["TensorStep", "tensor_step"]


#: Stock TorchRL transforms served after the tensor step (observation-only, no inverse).
STOCK_OBSERVATION_TRANSFORMS = (ObservationNorm, VecNorm, VecNormV2)


def _is_stock_observation(t, observations: set) -> bool:
    """Whether ``t`` is a stock observation transform acting in place on ``observations``."""
    if not isinstance(t, STOCK_OBSERVATION_TRANSFORMS) or getattr(t, "stateful", True) is False:
        return False  # a stateless VecNormV2 carries its statistics in the tensordict
    if list(getattr(t, "in_keys_inv", None) or []) or list(t.in_keys) != list(t.out_keys):
        return False
    return bool(t.in_keys) and set(t.in_keys) <= observations


def _parts(env: EnvBase):
    """``(base, parts, stock)`` of a supported env (its transforms' tensor parts, in the
    ``Compose``'s order, and its stock observation transforms), else ``None``."""
    levels = []  # (env, its transforms), innermost first: nested TransformedEnvs run as one
    base = env
    while isinstance(base, TransformedEnv):
        t = base.transform
        levels.insert(0, (base, list(t) if isinstance(t, Compose) else [t]))
        base = base.base_env
    if not isinstance(base, CascadeEnvBase):
        return None
    parts, others = [], []
    for level, t in ((level, t) for level, ts in levels for t in ts):
        hook = getattr(t, "_tensor_step", None)
        part = hook(level) if hook is not None else None
        if hook is not None and part is None:
            return None  # a transform of ours, configured in a way the fast path does not run
        (parts if part is not None else others).append(part if part is not None else t)
    outputs = ["observation", *(k for p in parts for k in p.output_keys)]
    if len(set(outputs)) != len(outputs) or sum(bool(p.action_outputs) for p in parts) > 1:
        return None
    if not all(_is_stock_observation(t, set(outputs)) for t in others):
        return None
    # the inverse path runs last to first: every input a part reads must exist when it runs
    provided = set()
    for p in reversed(parts):
        if any(k not in provided for k in p.needs):
            return None
        provided.update(p.provides)
    values = {env.reward_key, "cost", *base.state_dims}  # what the forward parts may read
    if env.reward_key != "reward" or any(k not in values for p in parts for k in p.reads):
        return None
    return base, parts, others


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
        state_keys (tuple of str): the carry's keys: the env's state entries, then what its
            transforms carry (a filter's and a controller's state, ``CostSum``'s running sums).
        output_keys (tuple of str): ``"reward"``, ``"cost"``, ``"observation"`` and the
            transforms' outputs (on a closed loop the plant action and tracking error keys).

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
        found = _parts(env)
        if found is None:
            raise ValueError(f"TensorStep does not support this env ({type(env).__name__}): "
                             "use env.step")
        self.env = env
        self.base, parts, self.stock = found
        self.inverse = [p for p in reversed(parts) if p.inverse is not None]  # run order
        self.forward = [p for p in parts if p.forward is not None]
        keys = list(self.base.state_dims)
        for p in [*self.inverse, *(p for p in parts if p.inverse is None)]:
            keys += [k for k in p.carry_keys if k not in keys]
        self.state_keys = tuple(keys)
        self.action_outputs = tuple(k for p in parts for k in p.action_outputs)
        self.output_keys = ("reward", "cost", "observation",
                            *(k for p in parts for k in p.output_keys))
        self.stock_keys = tuple(dict.fromkeys(k for t in self.stock for k in t.in_keys))
        self._root = TensorDict({}, env.batch_size, device=env.device)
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
            new, out, bad = self._fn(dict(carry), action, draws)
        else:
            new, out, bad = self._fn(dict(carry), action)
        if self.stock:
            out = self._stock_step(out)
        return new, out, bad

    def _stock_step(self, out: dict) -> dict:
        """The stock observation transforms on the step's observations, through TorchRL (each
        transform's ``_step``, in the ``Compose``'s order, as ``env.step`` runs them)."""
        nxt = TensorDict({k: out[k] for k in self.stock_keys}, self.env.batch_size,
                         device=self.env.device)
        for t in self.stock:  # the root is not read (only the stateful transforms are served)
            nxt = t._step(self._root, nxt)
        return {**out, **{k: nxt.get(k) for k in self.stock_keys}}

    def _step(self, carry: dict, action: torch.Tensor, noise: list | None = None):
        if noise is not None:  # pre-drawn process noise, read by the env's _noise hook
            self.base._noise_draws = list(noise)
        total = action.sum()
        inputs, new, out = {}, {}, {}
        plant = action
        for p in self.inverse:  # last to first, as the inverse path runs
            replaced = p.inverse(plant, carry, inputs, new, out)
            if replaced is not None:
                plant = replaced
                total = total + plant.sum()
        state = {k: carry[k] for k in self.base.state_dims}
        next_state, reward, cost = self.base.step_tensors(state, plant)
        for v in next_state.values():
            total = total + v.sum()
        total = total + reward.sum()
        new.update(next_state)
        values = {**next_state, "reward": reward, "cost": cost}
        for p in self.forward:  # first to last, as env.step's forward path runs
            p.forward(carry, values, new)
        out["reward"], out["cost"] = values["reward"], values["cost"]
        out["observation"] = self.base._observe(next_state)
        if noise is not None:
            self.base._noise_draws = None
        return new, out, ~torch.isfinite(total)

    def advance(self, carry: Mapping[str, torch.Tensor], action: torch.Tensor, step: int,
                checked: bool, *, action_checked: bool = False):
        """One step of a rollout with deferred checks: the action's shape check (unless
        ``action_checked``), the step, and with ``checked`` :meth:`check_step` at once (which
        raises); returns ``(next carry, outputs, nonfinite, action)`` — the flag to accumulate
        when not ``checked``, the action in the spec's dtype."""
        if not action_checked:
            action = self.checked_action(action)
        new, out, flag = self(carry, action)
        if checked:
            self.check_step(carry, action, new, out, step)
        return new, out, flag, action

    # ----------------------------------------------------------------------------- checks
    def check_step(self, carry: Mapping[str, torch.Tensor], action: torch.Tensor,
                   new: Mapping[str, torch.Tensor], out: Mapping[str, torch.Tensor],
                   step: int) -> None:
        """The checks ``env.step`` makes, on one step's tensors (eagerly, host syncs): raises
        the same ``ValueError`` (``non-finite action ...``, ``non-finite state 'k' after step
        ...``, ``non-finite reward after step ...``) with ``at step {step}`` appended."""
        try:
            check_finite("action", action)
            for k in self.action_outputs:
                check_finite("action", out[k])
            for k in self.base.state_dims:
                check_finite(f"state {k!r} after step", new[k])
            check_finite("reward after step", out["reward"])
        except ValueError as err:
            raise ValueError(f"{err} at step {step}") from None


def tensor_step(env: EnvBase, *, compile: bool = False) -> TensorStep | None:
    """A :class:`TensorStep` of ``env`` (cached on the env, one per ``compile`` value), or
    ``None`` when the env has parts it does not support, or with ``compile`` a part that
    cannot be traced (measurement noise's generator): then use ``env.step``."""
    found = _parts(env)
    if found is None or compile and not all(p.traceable for p in found[1]):
        return None
    cache = env.__dict__.setdefault("_tensor_steps", {})
    if compile not in cache:
        cache[compile] = TensorStep(env, compile=compile)
    return cache[compile]
