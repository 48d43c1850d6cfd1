"""Sequential (adaptive) certification of many pairs: sample in rounds, stop a pair once decided.

A pair with true failure probability ``p`` is looked at after each of ``R`` planned rounds,
with ``n_1 < n_2 < ... < n_R`` episodes in all (fresh, i.i.d. episodes each round). At look
``r`` its ``k_r`` failures give the exact Clopper–Pearson upper bound ``u_r`` and lower bound
``l_r`` at level ``1 - a_r``; the pair is *certified* (``u_r <= target``) or *refuted*
(``l_r > target``) and stops, or it stays undecided and gets the next round.

The level holds despite the early stops by **error spending** (Bonferroni over looks and
pairs, ``docs/certify.md`` has the derivation): the looks' errors ``a_1 .. a_R`` sum to the
pair's share ``a / m`` (``"joint"``, ``m`` pairs, family-wise) or ``a`` (``"per_pair"``). A
false certification of a pair with ``p > target`` needs ``u_r < p`` at some look, which has
probability at most ``sum_r a_r`` whether or not the earlier looks stopped it (each ``u_r``
is valid at its fixed ``n_r``); over the pairs the union bound gives ``a``. The same holds for
false refutations of pairs with ``p <= target``. :func:`plan_rounds` puts ``final_share`` of
the error on the last look (where the pairs without failures are certified) and splits the
rest evenly over the earlier ones; ``n_R`` is the fewest episodes that certify ``target``
with no failure at the last look's level, and ``n_1 .. n_R`` grow geometrically from
``first``.

A bound recomputed after each round at the full level (``a_r = a / m`` at every look) does
*not* hold: the false-certification rate of a pair just above the target grows with the
looks (``tests/test_coverage.py`` shows it).

Decisions need no bisection: ``u_r <= target`` exactly when ``k_r <= k_cert(r)`` and
``l_r > target`` exactly when ``k_r >= k_refute(r)``
(:func:`~cascade_rl.safety.confidence.decision_thresholds`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from cascade_rl.safety.confidence import (
    REGIONS,
    clopper_pearson_lower,
    clopper_pearson_upper,
    decision_thresholds,
    zero_failure_n,
)

__all__ = ["UNDECIDED", "CERTIFIED", "REFUTED", "DECISIONS", "RoundPlan", "plan_rounds",
           "plan_fixed", "SequentialCertifier"]

#: Pair status codes (``SequentialCertifier.status``).
UNDECIDED, CERTIFIED, REFUTED = 0, 1, -1
#: Status code -> word.
DECISIONS = {UNDECIDED: "undecided", CERTIFIED: "certified", REFUTED: "refuted"}


@dataclass(frozen=True)
class RoundPlan:
    """The looks of a sequential design, fixed before any episode runs.

    Attributes:
        sizes: cumulative episodes per pair at each look, strictly increasing.
        alphas: the error spent at each look (per pair and side), in (0, 1).
        target: the failure probability to certify.
        level: the stated confidence ``1 - a`` (family-wise for ``"joint"``).
        num_pairs: ``m``.
        region: ``"joint"`` or ``"per_pair"``.
    """

    sizes: tuple[int, ...]
    alphas: tuple[float, ...]
    target: float
    level: float
    num_pairs: int
    region: str = "joint"

    def __post_init__(self):
        if not self.sizes or len(self.sizes) != len(self.alphas):
            raise ValueError(f"need one alpha per look, got sizes {self.sizes} and alphas "
                             f"{self.alphas}")
        if any(b <= a for a, b in zip(self.sizes, self.sizes[1:])) or self.sizes[0] < 1:
            raise ValueError(f"sizes must be positive and strictly increasing, got {self.sizes}")
        if not all(0.0 < a < 1.0 for a in self.alphas):
            raise ValueError(f"every look's alpha must be in (0, 1), got {self.alphas}")
        if not 0.0 < self.target < 1.0 or not 0.0 < self.level < 1.0:
            raise ValueError(f"target and level must be in (0, 1), got {self.target}, "
                             f"{self.level}")
        if self.region not in REGIONS:
            raise ValueError(f"region must be one of {list(REGIONS)}, got {self.region!r}")

    @property
    def rounds(self) -> int:
        return len(self.sizes)

    @property
    def spent(self) -> float:
        """``sum_r a_r``: the error one pair can make (per side) over all its looks."""
        return float(sum(self.alphas))

    @property
    def max_episodes(self) -> int:
        """The episodes a pair gets when it is decided only at the last look (or never)."""
        return int(self.sizes[-1])


def _pair_alpha(level: float, num_pairs: int, region: str) -> float:
    if region not in REGIONS:
        raise ValueError(f"region must be one of {list(REGIONS)}, got {region!r}")
    return (1.0 - float(level)) / (num_pairs if region == "joint" else 1)


def plan_rounds(target: float, level: float, num_pairs: int, *, region: str = "joint",
                rounds: int = 6, first: int = 100, final_share: float = 0.9) -> RoundPlan:
    """The error-spending plan of :class:`SequentialCertifier` (module docstring).

    Args:
        target: the failure probability to certify, in (0, 1).
        level: the stated confidence ``1 - a``.
        num_pairs: ``m``.

    Keyword Args:
        region: ``"joint"`` (each pair spends ``a / m``) or ``"per_pair"`` (``a``).
        rounds: ``R`` planned looks (>= 1).
        first: episodes per pair in the first round.
        final_share: the share of a pair's error spent at the last look, in (0, 1)
            (ignored with ``rounds = 1``: the whole error at the one look).

    A ``first`` at or above the last look's ``n_R`` gives one look (the fixed design).

    Examples:
        >>> p = plan_rounds(0.01, 0.95, 99, rounds=4, first=100)
        >>> p.sizes, round(p.spent * 99, 12)
        ((100, 198, 389, 766), 0.05)
    """
    if int(rounds) < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    if not 0.0 < float(final_share) <= 1.0 or (int(rounds) > 1 and float(final_share) == 1.0):
        raise ValueError(f"final_share must be in (0, 1] (below 1 with rounds > 1), got "
                         f"{final_share}")
    if int(first) < 1:
        raise ValueError(f"first must be >= 1, got {first}")
    pair_alpha = _pair_alpha(level, num_pairs, region)
    rounds = int(rounds)
    last = pair_alpha * (float(final_share) if rounds > 1 else 1.0)
    n_last = zero_failure_n(1.0 - last, target)
    if rounds == 1 or int(first) >= n_last:
        return plan_fixed(zero_failure_n(1.0 - pair_alpha, target), target, level, num_pairs,
                          region=region)
    ratio = (n_last / int(first)) ** (1.0 / (rounds - 1))
    sizes = [min(n_last, math.ceil(int(first) * ratio**r - 1e-9)) for r in range(rounds)]
    sizes[-1] = n_last
    for r in range(1, rounds):  # strictly increasing even where the ceilings collide
        sizes[r] = max(sizes[r], sizes[r - 1] + 1)
    early = (pair_alpha - last) / (rounds - 1)
    return RoundPlan(tuple(sizes), (early,) * (rounds - 1) + (last,), float(target),
                     float(level), int(num_pairs), region)


def plan_fixed(n: int, target: float, level: float, num_pairs: int, *,
               region: str = "joint") -> RoundPlan:
    """The fixed design as a one-look plan: ``n`` episodes per pair, the whole error at once.

    Examples:
        >>> round(plan_fixed(760, 0.01, 0.95, 99).alphas[0] * 99, 12)
        0.05
    """
    return RoundPlan((int(n),), (_pair_alpha(level, num_pairs, region),), float(target),
                     float(level), int(num_pairs), region)


class SequentialCertifier:
    """The state of a sequential certification of ``plan.num_pairs`` pairs.

    Usage: while not :attr:`done`, run :meth:`round_episodes` fresh episodes for each pair of
    :meth:`pending` and pass their failure counts to :meth:`update`.

    Attributes:
        failures, episodes (Tensor): ``[m]`` int64 counts so far.
        status (Tensor): ``[m]`` int8, :data:`CERTIFIED` / :data:`REFUTED` / :data:`UNDECIDED`.
        decided_at (Tensor): ``[m]`` int64, the look (1-based) that decided the pair, 0 if none.
        look (int): looks made so far.

    Examples:
        >>> c = SequentialCertifier(plan_rounds(0.01, 0.95, 2, rounds=2, first=50))
        >>> c.pending().tolist(), c.round_episodes()
        ([0, 1], 50)
        >>> c.update(torch.tensor([0, 40])); c.status.tolist()
        [0, -1]
        >>> c.pending().tolist(), c.round_episodes()
        ([0], 328)
        >>> c.update(torch.tensor([0])); c.status.tolist(), c.episodes.tolist()
        ([1, -1], [378, 50])
    """

    def __init__(self, plan: RoundPlan):
        self.plan = plan
        m = plan.num_pairs
        self.failures = torch.zeros(m, dtype=torch.int64)
        self.episodes = torch.zeros(m, dtype=torch.int64)
        self.status = torch.zeros(m, dtype=torch.int8)
        self.decided_at = torch.zeros(m, dtype=torch.int64)
        self.look = 0
        self.thresholds = [decision_thresholds(n, plan.target, a)
                           for n, a in zip(plan.sizes, plan.alphas)]

    @property
    def done(self) -> bool:
        """Every pair decided, or every look made."""
        return self.look >= self.plan.rounds or not bool((self.status == UNDECIDED).any())

    def pending(self) -> torch.Tensor:
        """Indices of the undecided pairs (the ones the next round runs)."""
        return torch.nonzero(self.status == UNDECIDED).flatten()

    def round_episodes(self) -> int:
        """Fresh episodes per pending pair in the next round."""
        prev = self.plan.sizes[self.look - 1] if self.look else 0
        return int(self.plan.sizes[self.look] - prev)

    def update(self, failures: torch.Tensor) -> None:
        """Adds the next round's failure counts of the :meth:`pending` pairs (same order) and
        makes the look."""
        if self.done:
            raise ValueError("every pair is decided or every look made: no round is left")
        idx = self.pending()
        failures = torch.as_tensor(failures, dtype=torch.int64).reshape(-1)
        n_new = self.round_episodes()
        if failures.shape != idx.shape or bool(((failures < 0) | (failures > n_new)).any()):
            raise ValueError(f"need {idx.numel()} failure counts in [0, {n_new}], got "
                             f"{failures.tolist()}")
        self.failures[idx] += failures
        self.episodes[idx] += n_new
        k_cert, k_ref = self.thresholds[self.look]
        self.look += 1
        k = self.failures[idx]
        new = torch.where(k <= k_cert, CERTIFIED, torch.where(k >= k_ref, REFUTED, UNDECIDED))
        self.status[idx] = new.to(torch.int8)
        self.decided_at[idx] = torch.where(new != UNDECIDED, self.look, 0)

    def bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(upper, lower)`` ``[m]`` float64: each pair's Clopper–Pearson bounds at the level of
        its last look (``1 - a_r``), the bounds its decision rests on (NaN before any look)."""
        m = self.plan.num_pairs
        upper = torch.full((m,), math.nan, dtype=torch.float64)
        lower = torch.full((m,), math.nan, dtype=torch.float64)
        for n, a in zip(self.plan.sizes, self.plan.alphas):
            at = torch.nonzero(self.episodes == n).flatten()
            if at.numel():
                k = self.failures[at]
                upper[at] = clopper_pearson_upper(k, torch.full_like(k, n), 1.0 - a)
                lower[at] = clopper_pearson_lower(k, torch.full_like(k, n), 1.0 - a)
        return upper, lower
