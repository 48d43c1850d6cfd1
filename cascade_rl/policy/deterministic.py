"""A policy's deterministic action on tensors: ``obs -> action`` without the TensorDict plumbing.

The evaluation's hot loop (``docs/performance.md``): a :func:`~cascade_rl.policy.network.make_actor`
network run as ``addmm`` into reused buffers, then its distribution's deterministic sample.
Its hidden ``tanh`` is computed by one of two kernels
(:data:`~cascade_rl.config.common.TANH_KERNELS`):

- ``"torch"``: ``torch.tanh``, the module's own kernel: the module's action bit for bit;
- ``"sigmoid"``: ``tanh(z) = 2 sigmoid(2 z) - 1`` folded into the weights — the ``2``\\ s scale
  the weights (exact in binary floating point) and the ``- 1`` moves into the next layer's bias
  (``b - W 1``, summed in float64) — so a layer is ``sigmoid_(addmm(...))``. The same function
  of the weights; its float32 rounding differs from ``torch.tanh``'s (its action error against
  the float64 network at most 4x ``torch.tanh``'s, ``tests/test_deterministic_policy.py``), and
  on the 2-core AVX2 VM torch's sigmoid is ~3.7x faster than its tanh, the certificate's
  rollouts 1.8x per CPU-second (``docs/performance.md``).

The output's squash (``tanh`` of 2 entries) is the distribution's own in both.
"""

from __future__ import annotations

import torch
from torch import nn

from cascade_rl.config.common import TANH_KERNELS
from cascade_rl.policy.network import GaussianHead, ObservationScaler, TensorActor, actor_parts

__all__ = ["check_tanh", "deterministic_action", "lean_network"]


def check_tanh(kernel) -> str:
    """``kernel`` if it is one of :data:`~cascade_rl.config.common.TANH_KERNELS` (the hidden
    layers' tanh kernels, module docstring), else a ``ValueError`` naming it."""
    if kernel not in TANH_KERNELS:
        raise ValueError(f"tanh must be one of {list(TANH_KERNELS)}, got {kernel!r}")
    return kernel


def deterministic_action(policy, tanh: str | None = None):
    """``obs -> action`` of a :func:`~cascade_rl.policy.network.make_actor` policy (or a
    :class:`~cascade_rl.policy.file.DeterministicPolicy` of one) under
    ``ExplorationType.DETERMINISTIC`` on tensors — its network, then its distribution's
    deterministic sample, without the TensorDict plumbing and the log-prob — or ``None`` for
    another policy.

    Args:
        policy: the policy.
        tanh (str, optional): the hidden layers' kernel (:func:`check_tanh`); ``None``: a
            :class:`~cascade_rl.policy.file.DeterministicPolicy`'s own ``tanh``, else
            ``"torch"``. With ``"torch"`` the action is the module's bit for bit.
    """
    from cascade_rl.policy.file import DeterministicPolicy  # (it imports this module)

    if isinstance(policy, DeterministicPolicy):  # a policy file's module: the actor it wraps
        tanh = policy.tanh if tanh is None else tanh
        policy = policy.actor
    tanh = check_tanh("torch" if tanh is None else tanh)
    if actor_parts(policy) is None:
        return None
    actor = TensorActor(policy)
    lean = lean_network(actor.net, tanh)
    if lean is None:
        return lambda obs: actor(obs)[2].deterministic_sample
    state = {}

    def act(obs: torch.Tensor) -> torch.Tensor:
        if "dist" not in state:  # the distribution (its box) once, from the module's own call
            state["dist"] = actor(obs)[2]
        return state["dist"]._squash(lean(obs))

    return act


def lean_network(net, tanh: str = "torch"):
    """``obs -> loc`` of a :func:`~cascade_rl.policy.network.make_actor` network
    (``Sequential(ObservationScaler, MLP of Linear/Tanh, GaussianHead)``) with the hidden
    activations in place and without the head's scale (a deterministic action does not read
    it), or ``None`` for another layout (or weights that require grad under autograd).

    ``tanh="torch"`` gives the module's values bit for bit (the same kernels on the same
    inputs); ``"sigmoid"`` the folded kernel (module docstring). The weights are read (and
    folded) here: a network changed afterwards needs a new call.
    """
    check_tanh(tanh)
    if not isinstance(net, nn.Sequential) or len(net) != 3:
        return None
    scaler, mlp, head = net
    if not isinstance(scaler, ObservationScaler) or not isinstance(head, GaussianHead):
        return None
    layers = list(mlp)
    if not layers or any(not isinstance(m, nn.Linear) for m in layers[0::2]) or \
            any(not isinstance(m, nn.Tanh) for m in layers[1::2]) or len(layers) % 2 != 1:
        return None
    weights = [(m.weight, m.bias) for m in layers[0::2]]
    if any(b is None for _, b in weights) or torch.is_grad_enabled() and \
            any(w.requires_grad for w, _ in weights):
        return None  # (make_actor's layers have biases; under autograd: the module)
    if tanh == "sigmoid":
        weights = _fold_sigmoid(weights)
        activate = torch.Tensor.sigmoid_
    else:
        activate = torch.Tensor.tanh_
    loc, scale = scaler.loc, scaler.scale
    buffers: dict = {}

    def forward(obs: torch.Tensor) -> torch.Tensor:
        # ``addmm`` into buffers kept per batch shape: ``F.linear``'s kernel and values
        # without a fresh activation buffer per layer and step (the first touch of fresh pages
        # costs more than the layer on a VM); the output is read before the next call
        key = (tuple(obs.shape), obs.dtype, obs.device)
        if key not in buffers:
            rows = obs.reshape(-1, obs.shape[-1]).shape[0]
            buffers[key] = [torch.empty(rows, w.shape[0], dtype=obs.dtype, device=obs.device)
                            for w, _ in weights]
        x = ((obs - loc) / scale).reshape(-1, obs.shape[-1])
        for (w, b), out in zip(weights[:-1], buffers[key]):
            x = activate(torch.addmm(b, x, w.t(), out=out))
        w, b = weights[-1]
        y = torch.addmm(b, x, w.t(), out=buffers[key][-1])
        return y.reshape(*obs.shape[:-1], w.shape[0])

    return forward


def _fold_sigmoid(weights: list) -> list:
    """The layers ``(W, b)`` of ``x -> W_L tanh(... tanh(W_0 x + b_0) ...) + b_L`` rewritten
    for ``s_i = sigmoid(A_i s_{i-1} + c_i)``, ``y = A_L s_{L-1} + c_L``
    (``tanh z = 2 sigmoid(2z) - 1``):
    ``A_0 = 2 W_0, c_0 = 2 b_0``; hidden ``A_i = 4 W_i, c_i = 2 (b_i - W_i 1)``; last
    ``A_L = 2 W_L, c_L = b_L - W_L 1`` (row sums in float64, one rounding)."""
    out = []
    last = len(weights) - 1
    for i, (w, b) in enumerate(weights):  # in float64 on the CPU (MPS has no float64)
        w64, b64 = w.detach().cpu().double(), b.detach().cpu().double()
        if i > 0:  # the previous layer's 2 s - 1
            w64, b64 = 2.0 * w64, b64 - w64.sum(1)
        if i < last:  # this layer's sigmoid(2 z)
            w64, b64 = 2.0 * w64, 2.0 * b64
        out.append((w64.to(w.device, w.dtype).contiguous(), b64.to(b.device, b.dtype).contiguous()))
    return out
