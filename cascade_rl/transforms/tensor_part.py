"""A transform's part of the tensor step: what :class:`~cascade_rl.envs.TensorStep` runs for it.

A transform that the fast path serves defines ``_tensor_step(self, env) -> TensorPart | None``
(``None``: not as configured, the env then takes ``env.step``). The tensor step asks each
transform of the env for its part and knows none of them: it runs the parts' ``inverse`` last
to first (as TorchRL's inverse path does), the env's transition, then the parts' ``forward``
first to last (as ``env.step``'s forward path does), each on plain tensors. Each part runs the
very arithmetic of its transform's ``_inv_call``/``_step`` (the same functions), so the result
is ``env.step``'s bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

__all__ = ["TensorPart"]

#: ``inverse(action, carry, inputs, new, out) -> plant action or None``: ``action`` is the
#: action as it reaches this transform ``[*B, n_a]``; ``carry`` the step's input state;
#: ``inputs`` the entries earlier inverse parts provided (``provides``), to read and extend;
#: ``new`` the next carry and ``out`` the step's outputs, to write. A returned tensor replaces
#: the action passed on toward the env (an inner loop's plant action).
Inverse = Callable[..., "torch.Tensor | None"]
#: ``forward(carry, values, new)``: ``values`` holds ``"reward"``, ``"cost"`` and the post-step
#: state entries (to read and rewrite, as ``next`` entries); ``new`` the next carry.
Forward = Callable[..., None]


@dataclass(frozen=True)
class TensorPart:
    """One transform's share of the tensor step.

    Args:
        carry_keys (tuple of str): the per-env state this transform carries from step to step
            (its entries of the carry, e.g. a filter's last estimate).
        needs (tuple of str): inverse-path entries it reads (provided by a transform after it
            in the ``Compose``, whose inverse runs first).
        provides (tuple of str): inverse-path entries it writes into ``inputs``.
        output_keys (tuple of str): the step's outputs it adds (``"next"`` entries).
        action_outputs (tuple of str): those of its outputs that are a plant action (finite
            checked as ``"action"``, as its ``_inv_call`` checks).
        reads (tuple of str): the ``values`` entries its ``forward`` reads or rewrites.
        inverse (callable, optional): its inverse-path arithmetic (see :data:`Inverse`).
        forward (callable, optional): its forward-path arithmetic (see :data:`Forward`).
        traceable (bool): whether ``torch.compile`` can trace it (``False`` for a part that
            draws from a ``torch.Generator``: the compiled step then is not served and the
            callers take ``env.step``). Defaults to ``True``.
    """

    carry_keys: tuple[str, ...] = ()
    needs: tuple[str, ...] = ()
    provides: tuple[str, ...] = ()
    output_keys: tuple[str, ...] = ()
    action_outputs: tuple[str, ...] = ()
    reads: tuple[str, ...] = ()
    inverse: Inverse | None = None
    forward: Forward | None = None
    traceable: bool = True
