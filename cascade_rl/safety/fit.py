"""The empirical side of Theorem 1: rollout terms and a fitted contraction.

:func:`rollout_terms` turns per-step tracking errors and references into the theorem's
``e_t``, ``d_t``, ``e0`` and ``D``; :func:`fit_alpha_beta` fits the scalar inequality
``e_t <= alpha e_{t-1} + beta d_t`` to them (valid on the data only; the plant's
:func:`~cascade_rl.safety.certificate.lyapunov_certificate` is the certificate).

Axis convention: gain dimensions ``[*G]`` lead, then episodes ``N``, then time ``T``.
All computations are done in ``float64``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor

from cascade_rl.safety.certificate import DTYPE
from cascade_rl.safety.certificate import to_float64 as _t

__all__ = ["RolloutTerms", "fit_alpha_beta", "rollout_terms"]


class RolloutTerms(NamedTuple):
    """Empirical bound terms from rollouts (see :func:`rollout_terms`).

    Attributes:
        e: Mean absolute tracking error per step, ``[*G, T]`` (the tracking error's unit).
        d: Mean absolute reference increment per step, ``[*G, T]`` (the reference's unit),
            ``d[..., 0] = 0``.
        e0: Initial mean error ``e[..., 0]``, ``[*G]``.
        D: Total reference variation ``sum_{t>=1} d[..., t]``, ``[*G]``.
    """

    e: Tensor
    d: Tensor
    e0: Tensor
    D: Tensor




def fit_alpha_beta(
    e: Tensor,
    d: Tensor,
    alphas: Tensor | Sequence[float] | None = None,
    eps: float = 1e-12,
    atol: float = 0.0,
) -> tuple[Tensor, Tensor]:
    """Fit the scalar contraction ``e_t <= alpha e_{t-1} + beta d_t`` to rollout means.

    For every ``alpha`` on a grid in ``(0, 1)``, the smallest admissible
    ``beta(alpha) = max_{t>=1, d_t > eps} (e_t - alpha e_{t-1})_+ / d_t``. If at some step
    with ``d_t <= eps`` the error grows (``e_t - alpha e_{t-1} > atol``), that ``alpha`` is
    infeasible. Among feasible ``alpha``, return the one minimising the bound penalty
    ``(e_0 + beta D) / (1 - alpha)`` with ``D = sum_{t>=1} d_t``. Non-finite constraint
    entries (missing data, e.g. NaN from :func:`rollout_terms` with a mask) are ignored.
    ``beta`` is inflated by a relative ``1e-12`` so the inequality holds exactly in floating
    point on the data.

    This is an empirical fit, valid on the data only; prefer a plant's
    :func:`~cascade_rl.safety.certificate.lyapunov_certificate`
    for a certificate.

    Args:
        e: Mean tracking error per step ``[*G, T]``, ``t = 0..T-1``.
        d: Mean reference increment ``[*G, T]``; ``d[..., 0]`` is ignored (0).
        alphas: 1-D grid of candidate ``alpha`` in ``(0, 1)``; default 999 points
            ``0.001, 0.002, ..., 0.999``.
        eps: Increments ``d_t <= eps`` are treated as zero.
        atol: Tolerance on error growth at zero-increment steps.

    Returns:
        ``(alpha, beta)``, each ``[*G]`` float64. Where no grid ``alpha`` is feasible both
        are ``inf`` (test with ``torch.isfinite(alpha)``).

    Examples:
        >>> e = torch.tensor([1.0, 0.5, 0.25, 0.3])
        >>> d = torch.tensor([0.0, 0.0, 0.0, 0.1])
        >>> alpha, beta = fit_alpha_beta(e, d)
        >>> round(float(alpha), 3), round(float(beta), 3)
        (0.5, 1.75)
        >>> fit_alpha_beta(torch.tensor([1.0, 2.0]), torch.tensor([0.0, 0.0]))[0]
        tensor(inf, dtype=torch.float64)
    """
    e = _t(e)
    d = _t(d)
    e, d = torch.broadcast_tensors(e, d)
    if alphas is None:
        alphas = torch.linspace(0.0, 1.0, 1001, dtype=DTYPE)[1:-1]
    a = _t(alphas).reshape(-1)
    e0 = e[..., 0]
    e_prev = e[..., None, :-1]  # [*G, 1, T-1]
    e_next = e[..., None, 1:]
    d_next = d[..., None, 1:]
    D = torch.nan_to_num(d[..., 1:], nan=0.0).sum(dim=-1)

    growth = e_next - a[:, None] * e_prev  # [*G, K, T-1]
    valid = torch.isfinite(growth) & torch.isfinite(d_next)
    moving = valid & (d_next > eps)
    still = valid & ~(d_next > eps)
    ratio = torch.where(moving, growth.clamp_min(0.0) / torch.where(moving, d_next, 1.0), 0.0)
    beta = ratio.amax(dim=-1) if ratio.shape[-1] > 0 else ratio.sum(dim=-1)
    beta = beta * (1.0 + 1e-12)
    infeasible = (still & (growth > atol)).any(dim=-1)  # [*G, K]

    penalty = (e0[..., None] + beta * D[..., None]) / (1.0 - a)
    penalty = torch.where(infeasible | ~torch.isfinite(penalty), math.inf, penalty)
    best = penalty.argmin(dim=-1, keepdim=True)
    ok = torch.isfinite(penalty.gather(-1, best)).squeeze(-1)
    alpha_best = a.expand_as(penalty).gather(-1, best).squeeze(-1)
    beta_best = beta.gather(-1, best).squeeze(-1)
    inf = torch.full_like(alpha_best, math.inf)
    return torch.where(ok, alpha_best, inf), torch.where(ok, beta_best, inf)




def rollout_terms(
    tracking_error: Tensor,
    reference: Tensor,
    mask: Tensor | None = None,
) -> RolloutTerms:
    """Empirical bound terms ``e, d, e0, D`` from per-episode, per-step rollouts.

    Axis convention: inputs are ``[*G, N, T]`` (gain dims, episodes, time). The episode
    axis (``-2``) is averaged out:

    * ``e[..., t] = mean_n |tracking_error[..., n, t]|``,
    * ``d[..., t] = mean_n |reference[..., n, t] - reference[..., n, t-1]|`` for ``t >= 1``,
      ``d[..., 0] = 0`` (``r_{-1} = r_0``),
    * ``e0 = e[..., 0]``, ``D = sum_{t>=1} d[..., t]``.

    Args:
        tracking_error: Tracking error ``x_t - r_t`` (signed or absolute), ``[*G, N, T]``
            (the quadrotor: ``theta_t - theta*_t``, rad).
        reference: Inner reference ``r_t``, ``[*G, N, T]``.
        mask: Optional boolean ``[*G, N, T]``, true on valid steps (e.g. before termination).
            Means are taken over valid episodes only (an increment needs both steps
            valid); a step with no valid episode gives NaN in ``e``/``d`` and is skipped
            in ``D`` and by :func:`fit_alpha_beta`.

    Returns:
        :class:`RolloutTerms` with ``e, d`` of shape ``[*G, T]`` and ``e0, D`` of ``[*G]``.

    Examples:
        >>> err = torch.tensor([[[0.2, 0.1, 0.05], [0.4, -0.2, 0.1]]])  # [G=1, N=2, T=3]
        >>> ref = torch.tensor([[[0.0, 0.1, 0.1], [0.0, 0.0, 0.3]]])
        >>> terms = rollout_terms(err, ref)
        >>> [round(x, 3) for x in terms.e[0].tolist()], [round(x, 3) for x in terms.d[0].tolist()]
        ([0.3, 0.15, 0.075], [0.0, 0.05, 0.15])
        >>> round(float(terms.e0[0]), 3), round(float(terms.D[0]), 3)
        (0.3, 0.2)
    """
    err = _t(tracking_error).abs()
    ref = _t(reference)
    err, ref = torch.broadcast_tensors(err, ref)
    if err.dim() < 2:
        raise ValueError("inputs must have shape [*G, N, T] (at least 2 dims)")
    inc = torch.zeros_like(ref)
    inc[..., 1:] = (ref[..., 1:] - ref[..., :-1]).abs()
    if mask is None:
        e = err.mean(dim=-2)
        d = inc.mean(dim=-2)
    else:
        m = torch.as_tensor(mask, dtype=torch.bool).expand(err.shape)
        m_inc = m.clone()
        m_inc[..., 1:] = m[..., 1:] & m[..., :-1]
        e = _masked_mean(err, m)
        d = _masked_mean(inc, m_inc)
    e0 = e[..., 0]
    D = torch.nan_to_num(d[..., 1:], nan=0.0).sum(dim=-1)
    return RolloutTerms(e, d, e0, D)


def _masked_mean(x: Tensor, m: Tensor) -> Tensor:
    """Mean over axis -2 of ``x`` where ``m``; NaN where no entry is valid."""
    cnt = m.sum(dim=-2)
    tot = torch.where(m, x, 0.0).sum(dim=-2)
    return torch.where(cnt > 0, tot / cnt.clamp_min(1), math.nan)
