"""A coupling bound on the full-order failure probability for the noisy closed loop.

Theorem 1 of the paper is proven by coupling the full-order and the reduced-order chains and
then relaxing the per-step total variation (TV) twice: by a Lipschitz constant ``L`` in the
tracking error, and by the contraction ``e_t <= alpha e_{t-1} + beta d_t``. This module keeps
the coupling and drops both relaxations (``docs/certify.md``, "The coupling bound").

Setting. With velocity noise ``w_t ~ N(0, sigma^2 I)`` (the same law in both models), the full
and the reduced outer transitions from the same outer state ``s_t`` and the same action differ
only in the mean of the Gaussian velocity update: ``mu_full - mu_red = Delta_t`` (for the
quadrotor ``Delta_t = (F_t/m) dt [sin theta_t - sin theta*_t, cos theta_t - cos theta*_t]``);
positions follow from the new velocities by the same map in both models.

Maximal coupling. Run the full chain; at each step the reduced chain, while still equal to it,
copies the full step with probability ``r_t = min(1, k_red/k_full)`` at the realised next state
(else it draws from the normalised excess of ``k_red`` and goes on alone). The reduced chain so
built has exactly the reduced model's law, and while coupled both fail together, so

    P_full(fail) <= P_red(fail) + P(decoupled by T),   P(decoupled) = 1 - E_full[prod_t r_t]

* route B (``decoupling``, the tighter one): the per-episode ``1 - prod_t r_t`` in [0, 1],
  from the realised noise (:func:`log_coupling_ratio`);
* route A (``tv_sum``, the exact-TV route): ``1 - prod_t r_t <= sum_t (1 - r_t)`` and
  ``E[1 - r_t | past] = TV_t = 2 Phi(|Delta_t| / (2 sigma)) - 1`` (:func:`gaussian_tv`), so
  ``P(decoupled) <= E_full[sum_t TV_t]``; the per-episode sum lies in ``[0, T]``. (Clipping it,
  ``E[min(1, sum_t TV_t)]``, is *not* a valid bound in general: the TV of later steps may be
  large exactly on the paths that stayed coupled.)

Sampling error. Both expectations are estimated from the N episodes of a pair and the reduced
failure probability from the reduced model's N episodes; with ``level`` the confidence and
``eps = 1 - level``, each is bounded at confidence ``1 - eps/2`` (union bound): the reduced
failure by Clopper–Pearson (:func:`~cascade_rl.safety.confidence.clopper_pearson_upper`), the
decoupling probability by the Chernoff–Hoeffding (relative-entropy) bound for means of
variables in [0, 1] (:func:`kl_upper`; route A on ``tv_sum / T``). So, with probability at
least ``level`` (per pair),

    P_full(safe) >= 1 - U_red - U_dec.

The bounds are computed in float64; :class:`CouplingMonitor` evaluates the per-step terms in the
env's dtype and sums them in float64.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from cascade_rl.safety.confidence import clopper_pearson_upper

__all__ = [
    "NO_NOISE_REASON",
    "NO_MODEL_REASON",
    "NON_POSITIVE_REASON",
    "CouplingBound",
    "CouplingMonitor",
    "gaussian_tv",
    "log_coupling_ratio",
    "kl_upper",
    "coupling_bound",
]

#: Reason of a vacuous coupling bound without noise.
NO_NOISE_REASON = ("no transition noise (sigma = 0): the kernels are point masses, TV_t = 1 "
                   "wherever the inner state x_t differs from its reference r_t, so the chains "
                   "decouple at the first step")
#: Reason of a vacuous coupling bound on a plant without a transition-gap model.
NO_MODEL_REASON = "the plant has no transition_gap (coupling bound not available)"
#: Reason of a coupling bound that is <= 0.
NON_POSITIVE_REASON = "bound is non-positive (U_red + U_dec >= 1)"


def _t(x) -> Tensor:
    return torch.as_tensor(x, dtype=torch.float64)


def gaussian_tv(gap: Tensor, sigma: Tensor | float) -> Tensor:
    """Exact TV between ``N(mu1, sigma^2 I)`` and ``N(mu2, sigma^2 I)`` with ``|mu1 - mu2| =
    gap``: ``2 Phi(gap / (2 sigma)) - 1 = erf(gap / (2 sqrt(2) sigma))``.

    ``sigma = 0``: 1 where ``gap > 0``, 0 where ``gap = 0`` (point masses). Float64.

    Examples:
        >>> round(float(gaussian_tv(torch.tensor(0.2), 0.1)), 6)  # 2 Phi(1) - 1
        0.682689
        >>> gaussian_tv(torch.tensor([0.0, 1e-3]), 0.0).tolist()
        [0.0, 1.0]
    """
    gap, sigma = torch.broadcast_tensors(_t(gap).abs(), _t(sigma))
    safe = torch.where(sigma > 0, sigma, torch.ones_like(sigma))
    tv = torch.erf(gap / (2.0 * math.sqrt(2.0) * safe))
    return torch.where(sigma > 0, tv, (gap > 0).to(tv.dtype))


def log_coupling_ratio(gap: Tensor, xi: Tensor, sigma: Tensor | float) -> Tensor:
    """``log min(1, k_red / k_full)`` at the realised next state of the full chain.

    ``k_full = N(mu_full, sigma^2 I)``, ``k_red = N(mu_full - gap, sigma^2 I)`` and the full
    chain's next value ``mu_full + sigma xi``: ``log k_red/k_full = -xi.u - |u|^2 / 2`` with
    ``u = gap / sigma``.

    Args:
        gap (Tensor): ``[*B, k]`` ``mu_full - mu_red``.
        xi (Tensor): ``[*B, k]`` the full chain's standardised noise draw.
        sigma: the noise std (``> 0``).

    Returns:
        ``[*B]``, ``<= 0``, float64.

    Examples:
        >>> float(log_coupling_ratio(torch.tensor([[0.0, 0.0]]), torch.randn(1, 2), 0.1)[0]) == 0
        True
        >>> round(float(log_coupling_ratio(torch.tensor([[0.1]]), torch.tensor([[0.0]]), 0.1)), 6)
        -0.5
    """
    u = _t(gap) / _t(sigma)[..., None]
    return torch.clamp(-(_t(xi) * u).sum(-1) - 0.5 * (u * u).sum(-1), max=0.0)


def _kl(p: Tensor, q: Tensor) -> Tensor:
    """Bernoulli relative entropy ``kl(p, q)`` (``0 log 0 = 0``)."""
    q = q.clamp(1e-300, 1.0 - 1e-16)
    a = torch.where(p > 0, p * torch.log(p / q), torch.zeros_like(p))
    b = torch.where(p < 1, (1 - p) * torch.log((1 - p) / (1 - q)), torch.zeros_like(p))
    return a + b


def kl_upper(mean: Tensor, n: Tensor | int, confidence: float = 0.95, iters: int = 60) -> Tensor:
    """One-sided upper confidence bound on ``E X`` from the mean of ``n`` i.i.d. ``X in [0, 1]``.

    The Chernoff–Hoeffding bound (Hoeffding 1963, Thm 1: the mean of bounded variables has the
    tails of a binomial proportion's Chernoff bound): the largest ``q >= mean`` with
    ``n kl(mean, q) <= log(1 / (1 - confidence))``. Always at least as tight as Hoeffding's
    ``mean + sqrt(log(1/eps) / (2 n))`` (Pinsker); about ``log(1/eps) / n`` at mean 0.

    Examples:
        >>> round(float(kl_upper(torch.tensor(0.0), 1000)), 6)  # 1 - exp(-log(20) / 1000)
        0.002991
        >>> hoeffding = 0.3 + math.sqrt(math.log(20) / 2000)
        >>> bool(kl_upper(torch.tensor(0.3), 1000) < hoeffding)
        True
    """
    if not 0.0 < float(confidence) < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    mean = _t(mean).clamp(0.0, 1.0)
    n = _t(n)
    mean, n = torch.broadcast_tensors(mean, n)
    c = math.log(1.0 / (1.0 - float(confidence))) / n
    lo, hi = mean.clone(), torch.ones_like(mean)
    for _ in range(iters):  # kl(mean, q) increases in q >= mean
        mid = (lo + hi) / 2
        inside = _kl(mean, mid) <= c
        lo, hi = torch.where(inside, mid, lo), torch.where(inside, hi, mid)
    return torch.where(mean >= 1.0, torch.ones_like(hi), hi)


class CouplingMonitor:
    """A ``step_hook`` of :func:`~cascade_rl.evaluation.rollout.rollout_records` that sums,
    per episode, the exact TV and the log coupling ratio along a closed-loop rollout.

    Per step it computes, in the inputs' dtype, :func:`gaussian_tv` of ``|gap|`` and
    :func:`log_coupling_ratio` at ``xi = residual / sigma`` (the same formulas, without the
    float64 copies: on the paper's grid with N = 1000 this is a few tenths of a second), and
    adds them to float64 sums.

    Args:
        gap_fn: ``td -> (gap [*B, k], residual [*B, k])`` from one step's tensordict (the
            plant's :meth:`~cascade_rl.plants.CascadePlant.transition_gap`), or ``None`` where
            the plant has no such model (:attr:`available` then turns ``False``).
        sigma (float): the noise std (``> 0``).

    Attributes:
        tv_sum (Tensor): ``[*B]`` ``sum_t TV_t`` (route A's per-episode value, in ``[0, T]``).
        log_coupled (Tensor): ``[*B]`` ``sum_t log r_t`` (route B: ``1 - exp`` of it is the
            probability that the maximal coupling broke, given the path).
        steps (int): steps seen.
    """

    def __init__(self, gap_fn, sigma: float):
        if not float(sigma) > 0:
            raise ValueError(f"the coupling monitor needs sigma > 0, got {sigma}")
        self.gap_fn, self.sigma = gap_fn, float(sigma)
        self.tv_sum = self.log_coupled = None
        self.steps = 0
        self.available = True

    def __call__(self, td) -> None:
        out = self.gap_fn(td)
        if out is None:  # the plant has no transition-gap model
            self.available = False
            return
        gap, residual = out
        g2 = (gap * gap).sum(-1)
        # log k_red/k_full at mu_full + residual: -(residual.gap + |gap|^2 / 2) / sigma^2
        logr = ((residual * gap).sum(-1) + 0.5 * g2).mul_(-1.0 / self.sigma ** 2).clamp_(max=0.0)
        tv = torch.erf(g2.sqrt_().mul_(1.0 / (2.0 * math.sqrt(2.0) * self.sigma)))
        if self.tv_sum is None:
            self.tv_sum = torch.zeros(tv.shape, dtype=torch.float64, device=tv.device)
            self.log_coupled = torch.zeros_like(self.tv_sum)
        self.tv_sum.add_(tv)
        self.log_coupled.add_(logr)
        self.steps += 1

    @property
    def decoupling(self) -> Tensor:
        """``[*B]`` ``1 - prod_t r_t`` in [0, 1]: route B's per-episode value."""
        return -torch.expm1(self.log_coupled)


class CouplingBound(NamedTuple):
    """Per-pair results of :func:`coupling_bound` (all ``[G]``, float64 or bool)."""

    reduced_upper: Tensor  # Clopper–Pearson upper bound on P_red(fail), confidence 1 - eps/2
    decoupling: Tensor  # route B: mean over episodes of 1 - prod_t r_t
    decoupling_upper: Tensor  # its upper confidence bound (kl), confidence 1 - eps/2
    bound: Tensor  # 1 - reduced_upper - decoupling_upper (NaN where vacuous)
    vacuous: Tensor
    tv_sum: Tensor  # route A: mean over episodes of sum_t TV_t
    tv_upper: Tensor  # T * kl_upper(tv_sum / T)
    bound_tv: Tensor
    vacuous_tv: Tensor


def coupling_bound(reduced_failures, n_reduced, decoupling: Tensor, tv_sum: Tensor,
                   horizon: int, confidence: float = 0.95) -> CouplingBound:
    """The coupling lower bounds on P(safe) of ``G`` pairs from ``[G, N]`` per-episode values.

    Args:
        reduced_failures: failed episodes of the reduced model (scalar or ``[G]``).
        n_reduced: its number of episodes.
        decoupling (Tensor): ``[G, N]`` per-episode ``1 - prod_t r_t``
            (:attr:`CouplingMonitor.decoupling`).
        tv_sum (Tensor): ``[G, N]`` per-episode ``sum_t TV_t``.
        horizon (int): T (route A's range ``[0, T]``).
        confidence (float): joint confidence of each pair's bound (split equally between the
            reduced-failure and the decoupling bound). Defaults to 0.95.

    Examples:
        >>> cb = coupling_bound(0, 1000, torch.zeros(2, 1000), torch.zeros(2, 1000), 200)
        >>> [round(float(x), 4) for x in (cb.reduced_upper[0], cb.decoupling_upper[0])]
        [0.0037, 0.0037]
        >>> round(float(cb.bound[0]), 4), bool(cb.vacuous[0])
        (0.9926, False)
    """
    if not 0.0 < float(confidence) < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    dec, tv = _t(decoupling), _t(tv_sum)
    g, n = dec.shape
    half = 1.0 - (1.0 - float(confidence)) / 2.0
    red_u = clopper_pearson_upper(_t(reduced_failures).round(), _t(n_reduced), half)
    red_u = red_u.expand(g) if red_u.ndim == 0 else red_u
    dec_mean = dec.mean(-1)
    dec_u = kl_upper(dec_mean, n, half)
    tv_mean = tv.mean(-1)
    tv_u = float(horizon) * kl_upper((tv_mean / float(horizon)).clamp(0.0, 1.0), n, half)
    value = 1.0 - red_u - dec_u
    value_tv = 1.0 - red_u - tv_u
    vac, vac_tv = ~(value > 0), ~(value_tv > 0)
    return CouplingBound(red_u, dec_mean, dec_u, torch.where(vac, math.nan, value), vac,
                         tv_mean, tv_u, torch.where(vac_tv, math.nan, value_tv), vac_tv)
