"""The certificates keep their stated level: false-certification rates on synthetic pairs.

Synthetic Bernoulli pairs with a known failure probability ``p`` just above the target (where
a certificate is most often wrong) run through the real decision code
(:class:`~cascade_rl.safety.sequential.SequentialCertifier`, the Clopper–Pearson thresholds),
with binomial failure counts instead of rollouts. A pair with ``p > target`` that ends
certified is a false certification; its rate (per pair) and the rate of families with any
false certification (jointly) must stay at most ``1 - level`` within three Monte-Carlo
standard errors, for the fixed and the adaptive design. The same checks on the broken rules —
a bound recomputed after each round at the full level, and per-pair bounds read as a joint
statement — exceed the level, so these tests fail when the rule is broken.
"""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from cascade_rl.safety.sequential import (
    CERTIFIED,
    REFUTED,
    RoundPlan,
    SequentialCertifier,
    plan_fixed,
    plan_rounds,
)

A = 0.05  # 1 - level
LEVEL = 1.0 - A


def _rates(plan: RoundPlan, p: float, reps: int, seed: int = 0) -> tuple[float, float, float]:
    """``(per-pair certified rate, family rate of any certified, per-pair refuted rate)`` of
    ``reps`` independent families of ``plan.num_pairs`` pairs, each with failure
    probability ``p``."""
    m = plan.num_pairs
    cert = SequentialCertifier(dataclasses.replace(plan, num_pairs=m * reps))
    gen = torch.Generator().manual_seed(seed)
    while not cert.done:
        idx, n = cert.pending(), cert.round_episodes()
        k = torch.binomial(torch.full((idx.numel(),), float(n), dtype=torch.float64),
                           torch.full((idx.numel(),), float(p), dtype=torch.float64),
                           generator=gen)
        cert.update(k.long())
    certified = (cert.status == CERTIFIED).reshape(reps, m)
    refuted = (cert.status == REFUTED).float().mean().item()
    return certified.float().mean().item(), certified.any(1).float().mean().item(), refuted


def _ceiling(reps: int) -> float:
    """The level plus three Monte-Carlo standard errors of a rate near it."""
    return A + 3.0 * math.sqrt(A * (1.0 - A) / reps)


#: A design with many looks and a large final N, where a bound without spending is far off:
#: cumulative episodes 50 .. 1131 over 10 looks, target 0.1.
TARGET = 0.1
SIZES = tuple(int(50 * 2 ** (r / 2)) for r in range(10))


@pytest.mark.parametrize("ratio", [1.02, 1.05])
def test_sequential_per_pair_false_certification_within_level(ratio):
    p, reps = TARGET * ratio, 20000
    spent = RoundPlan(SIZES, (A / len(SIZES),) * len(SIZES), TARGET, LEVEL, 1, "per_pair")
    fixed = plan_fixed(SIZES[-1], TARGET, LEVEL, 1, region="per_pair")
    planned = plan_rounds(TARGET, LEVEL, 1, region="per_pair", rounds=8, first=10)
    for plan in (spent, fixed, planned):
        rate, _, _ = _rates(plan, p, reps)
        assert rate <= _ceiling(reps), (plan, rate)


def test_naive_per_round_bound_exceeds_the_level():
    """The broken rule: every look at the full level (no spending)."""
    reps = 20000
    naive = RoundPlan(SIZES, (A,) * len(SIZES), TARGET, LEVEL, 1, "per_pair")
    rate, _, _ = _rates(naive, TARGET * 1.02, reps)
    assert rate > _ceiling(reps) + 0.03  # measured 0.126 against the level 0.05
    spent = dataclasses.replace(naive, alphas=(A / len(SIZES),) * len(SIZES))
    assert _rates(spent, TARGET * 1.02, reps)[0] <= _ceiling(reps)


def test_joint_false_certification_within_level_and_per_pair_bounds_do_not_hold_jointly():
    """Ten pairs, all just above the target (the worst case for the family): the joint
    (Bonferroni) fixed and adaptive designs keep the family-wise rate, the per-pair bounds
    read as a region do not, nor does a joint design without spending over its looks."""
    m, reps, p = 10, 4000, TARGET * 1.02
    joint_fixed = plan_fixed(SIZES[-1], TARGET, LEVEL, m, region="joint")
    joint_adaptive = RoundPlan(SIZES, (A / (m * len(SIZES)),) * len(SIZES), TARGET, LEVEL, m)
    joint_planned = plan_rounds(TARGET, LEVEL, m, rounds=6, first=20)
    for plan in (joint_fixed, joint_adaptive, joint_planned):
        _, family, _ = _rates(plan, p, reps, seed=1)
        assert family <= _ceiling(reps), (plan, family)
    per_pair = plan_fixed(SIZES[-1], TARGET, LEVEL, m, region="per_pair")
    assert _rates(per_pair, p, reps, seed=1)[1] > _ceiling(reps) + 0.05
    naive = RoundPlan(SIZES, (A / m,) * len(SIZES), TARGET, LEVEL, m)
    assert _rates(naive, p, reps, seed=1)[1] > _ceiling(reps)


def test_false_refutation_within_level():
    """A pair exactly at the target is refuted (lower bound above it) at most at the level."""
    reps = 20000
    planned = plan_rounds(TARGET, LEVEL, 1, region="per_pair", rounds=8, first=10)
    spent = RoundPlan(SIZES, (A / len(SIZES),) * len(SIZES), TARGET, LEVEL, 1, "per_pair")
    for plan in (planned, spent):
        assert _rates(plan, TARGET, reps, seed=2)[2] <= _ceiling(reps)


def test_clear_pairs_are_decided_early():
    """The adaptive design's saving: a clearly failing pair stops at the first look, a pair
    with no failure is certified at the last."""
    plan = plan_rounds(0.01, LEVEL, 2, rounds=4, first=100)
    cert = SequentialCertifier(plan)
    cert.update(torch.tensor([0, 60]))
    assert cert.status.tolist() == [0, REFUTED] and cert.decided_at.tolist() == [0, 1]
    while not cert.done:
        cert.update(torch.zeros(cert.pending().numel(), dtype=torch.int64))
    assert cert.status.tolist() == [CERTIFIED, REFUTED]
    assert cert.episodes.tolist() == [plan.max_episodes, 100]
    upper, lower = cert.bounds()
    assert float(upper[0]) <= 0.01 < float(lower[1])


@pytest.mark.parametrize("region, m", [("joint", 99), ("joint", 4), ("per_pair", 1)])
@pytest.mark.parametrize("rounds, share", [(2, 0.5), (6, 0.9), (10, 0.3)])
def test_the_plan_spends_exactly_the_pairs_error(region, m, rounds, share):
    """The looks' errors sum to ``a / m`` (joint) or ``a`` (per pair), the last look gets its
    share, and ``n_R`` is the fewest episodes certifying with no failure at that look."""
    from cascade_rl.safety.confidence import zero_failure_n

    plan = plan_rounds(0.01, LEVEL, m, region=region, rounds=rounds, first=20,
                       final_share=share)
    pair = A / (m if region == "joint" else 1)
    assert plan.spent == pytest.approx(pair, rel=1e-12) and plan.rounds == rounds
    assert plan.alphas[-1] == pytest.approx(share * pair, rel=1e-12)
    assert plan.sizes[-1] == zero_failure_n(1.0 - plan.alphas[-1], 0.01)
