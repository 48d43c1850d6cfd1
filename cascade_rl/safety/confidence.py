"""Exact (Clopper–Pearson) confidence bounds on a failure probability from Monte-Carlo counts.

With ``k`` failures among ``n`` independent episodes, the one-sided upper bound ``u`` at
confidence ``c`` is the ``p`` with ``P(Bin(n, p) <= k) = 1 - c`` (``u = 1`` when ``k = n``);
the lower bound ``l`` is the ``p`` with ``P(Bin(n, p) >= k) = 1 - c`` (``l = 0`` when
``k = 0``). They hold whatever the true ``p``: ``P(p <= u) >= c``. Computed in float64 by
bisection on the exact binomial tail (no SciPy needed), vectorised over any shape.
"""

from __future__ import annotations

import math

import torch

__all__ = ["binomial_cdf", "clopper_pearson_upper", "clopper_pearson_lower", "REGIONS",
           "CORRECTION", "pair_level", "zero_failure_n", "binomial_cdf_all",
           "decision_thresholds"]


def binomial_cdf(k: torch.Tensor, n: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """``P(Bin(n, p) <= k)`` (float64, broadcast), summed exactly in log space.

    Examples:
        >>> round(float(binomial_cdf(torch.tensor(1), torch.tensor(2), torch.tensor(0.5))), 6)
        0.75
    """
    k, n, p = (torch.as_tensor(x, dtype=torch.float64) for x in (k, n, p))
    k, n, p = torch.broadcast_tensors(k, n, p)
    # only the terms i <= min(k, n) count: the sum runs to the largest of them, not to n (a
    # bound at n = 77 000 with a few failures sums a few terms, not 77 000)
    i_max = max(0, int(torch.minimum(k, n).max().item())) if n.numel() else 0
    i = torch.arange(i_max + 1, dtype=torch.float64).reshape(*([1] * k.ndim), -1)
    kk, nn, pp = k[..., None], n[..., None], p[..., None]
    logc = torch.lgamma(nn + 1) - torch.lgamma(i + 1) - torch.lgamma(nn - i + 1)
    logp = torch.where(i > 0, i * torch.log(pp), torch.zeros_like(i * pp))
    logq = torch.where(nn - i > 0, (nn - i) * torch.log1p(-pp), torch.zeros_like(i * pp))
    terms = torch.exp(logc + logp + logq)
    terms = torch.where((i <= kk) & (i <= nn), terms, torch.zeros_like(terms))
    return terms.sum(-1).clamp(0.0, 1.0)


def _bisect(f, shape, iters: int = 60) -> torch.Tensor:
    lo = torch.zeros(shape, dtype=torch.float64)
    hi = torch.ones(shape, dtype=torch.float64)
    for _ in range(iters):  # f decreasing in p: find f(p) = 0
        mid = (lo + hi) / 2
        below = f(mid) > 0
        lo, hi = torch.where(below, mid, lo), torch.where(below, hi, mid)
    return (lo + hi) / 2


def _check(k, n, confidence):
    k = torch.as_tensor(k, dtype=torch.float64)
    n = torch.as_tensor(n, dtype=torch.float64)
    k, n = torch.broadcast_tensors(k, n)
    if not 0.0 < float(confidence) < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if bool(((k < 0) | (k > n) | (n < 1)).any()):
        raise ValueError("need 0 <= k <= n and n >= 1 for a binomial bound")
    return k, n


def clopper_pearson_upper(k, n, confidence: float = 0.95) -> torch.Tensor:
    """One-sided exact upper confidence bound on ``p`` from ``k`` failures in ``n`` trials.

    Examples:
        >>> round(float(clopper_pearson_upper(0, 100)), 4)  # 1 - 0.05 ** (1 / 100)
        0.0295
        >>> float(clopper_pearson_upper(5, 5))
        1.0
    """
    k, n = _check(k, n, confidence)
    alpha = 1.0 - float(confidence)
    u = _bisect(lambda p: binomial_cdf(k, n, p) - alpha, k.shape)
    return torch.where(k >= n, torch.ones_like(u), u)


def clopper_pearson_lower(k, n, confidence: float = 0.95) -> torch.Tensor:
    """One-sided exact lower confidence bound on ``p`` from ``k`` failures in ``n`` trials.

    Examples:
        >>> float(clopper_pearson_lower(0, 100))
        0.0
        >>> round(float(clopper_pearson_lower(100, 100)), 4)  # 0.05 ** (1 / 100)
        0.9705
    """
    k, n = _check(k, n, confidence)
    alpha = 1.0 - float(confidence)
    # P(Bin(n, p) >= k) = 1 - P(<= k - 1) increases in p: solve 1 - cdf(k - 1) = alpha
    lo = _bisect(lambda p: alpha - (1.0 - binomial_cdf(k - 1, n, p)), k.shape)
    return torch.where(k <= 0, torch.zeros_like(lo), lo)


#: How a set of per-pair bounds is read: ``"joint"``, a family-wise statement over the pairs
#: (Bonferroni: each pair at ``1 - (1 - level) / m``); ``"per_pair"``, each pair on its own.
REGIONS = ("joint", "per_pair")
#: The name of the family-wise correction of the ``"joint"`` region (printed with it).
CORRECTION = "Bonferroni"


def pair_level(level: float, num_pairs: int, region: str = "joint") -> float:
    """The per-pair confidence that makes ``num_pairs`` bounds hold as ``region`` says.

    ``"joint"``: ``1 - (1 - level) / num_pairs`` (Bonferroni: the union of the ``m`` pairs'
    error events has probability at most ``m (1 - level) / m``); ``"per_pair"``: ``level``.

    Examples:
        >>> round(pair_level(0.95, 99), 6), pair_level(0.95, 99, "per_pair")
        (0.999495, 0.95)
    """
    if region not in REGIONS:
        raise ValueError(f"region must be one of {list(REGIONS)}, got {region!r}")
    if num_pairs < 1:
        raise ValueError(f"num_pairs must be >= 1, got {num_pairs}")
    return 1.0 - (1.0 - float(level)) / num_pairs if region == "joint" else float(level)


def zero_failure_n(level: float, target: float) -> int:
    """The fewest episodes whose bound at ``level`` certifies ``target`` with 0 failures:
    ``ceil(ln(1 - level) / ln(1 - target))`` (``u = 1 - (1 - level)^(1/N)``).

    Examples:
        >>> zero_failure_n(0.95, 0.01), zero_failure_n(pair_level(0.95, 99), 0.01)
        (299, 756)
    """
    x = math.log(1.0 - float(level)) / math.log1p(-float(target))
    if not math.isfinite(x) or x > 2.0**62:
        raise ValueError(f"certifying target {target:g} at level {level!r} needs about {x:.3g} "
                         "episodes: more than any run can make (docs/configuration.md, limits)")
    n = max(1, math.ceil(x))
    return n + 1 if 1.0 - (1.0 - level) ** (1.0 / n) > target else n


def binomial_cdf_all(n: int, p: float) -> torch.Tensor:
    """``P(Bin(n, p) <= k)`` for every ``k = 0 .. n`` (float64 ``[n + 1]``), one cumulative sum
    of the pmf (``O(n)``, for the large ``n`` of strict targets).

    Examples:
        >>> [round(x, 4) for x in binomial_cdf_all(2, 0.5).tolist()]
        [0.25, 0.75, 1.0]
    """
    k = torch.arange(n + 1, dtype=torch.float64)
    p = torch.tensor(float(p), dtype=torch.float64)
    logc = math.lgamma(n + 1) - torch.lgamma(k + 1) - torch.lgamma(n - k + 1)
    logpmf = logc + k * torch.log(p) + (n - k) * torch.log1p(-p)
    return torch.cumsum(torch.exp(logpmf), 0).clamp(0.0, 1.0)


def decision_thresholds(n: int, target: float, alpha: float) -> tuple[int, int]:
    """The failure counts that decide a pair after ``n`` episodes at error ``alpha``.

    Returns ``(k_cert, k_refute)``: the Clopper–Pearson upper bound at ``1 - alpha`` is at most
    ``target`` exactly when ``k <= k_cert`` (``P(Bin(n, target) <= k) <= alpha``; ``-1``: no
    count certifies), and the lower bound exceeds ``target`` exactly when ``k >= k_refute``
    (``P(Bin(n, target) >= k) < alpha``; ``n + 1``: no count refutes). Both follow from the
    bounds' monotonicity in ``p``, so no bisection is needed.

    Examples:
        >>> decision_thresholds(299, 0.01, 0.05)  # 0 failures certify, 7 refute
        (0, 7)
        >>> decision_thresholds(100, 0.01, 0.05)
        (-1, 4)
    """
    cdf = binomial_cdf_all(int(n), float(target))
    certify = torch.nonzero(cdf <= alpha)
    k_cert = int(certify[-1]) if certify.numel() else -1
    tail = 1.0 - torch.cat([torch.zeros(1, dtype=torch.float64), cdf[:-1]])  # P(>= k)
    refute = torch.nonzero(tail < alpha)
    k_ref = int(refute[0]) if refute.numel() else int(n) + 1
    return k_cert, k_ref
