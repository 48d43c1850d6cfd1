"""Exact (Clopper-Pearson) bounds and the per-pair certificate of the gain grid."""

import math

import pytest
import torch

from cascade_rl.config.settings import compose_settings
from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
from cascade_rl.evaluation.rollout import evaluation_initial_states
from cascade_rl.plants import get_plant
from cascade_rl.policy.file import DeterministicPolicy
from cascade_rl.policy.network import make_actor
from cascade_rl.safety.confidence import (
    binomial_cdf,
    binomial_cdf_all,
    clopper_pearson_lower,
    clopper_pearson_upper,
    decision_thresholds,
    pair_level,
    zero_failure_n,
)


def test_closed_forms_and_the_defining_tail():
    n = torch.tensor([10, 100, 1000])
    torch.testing.assert_close(clopper_pearson_upper(0, n), 1 - 0.05 ** (1 / n.double()))
    torch.testing.assert_close(clopper_pearson_lower(n, n), 0.05 ** (1 / n.double()))
    assert clopper_pearson_upper(7, 7).item() == 1.0 and clopper_pearson_lower(0, 9).item() == 0
    k = torch.arange(0, 30)
    u = clopper_pearson_upper(k, 200, 0.9)
    torch.testing.assert_close(binomial_cdf(k, 200, u), torch.full((30,), 0.1, dtype=torch.float64),
                               atol=1e-9, rtol=0)
    assert bool((u[1:] > u[:-1]).all())  # more failures, a larger bound
    lo = clopper_pearson_lower(k, 200, 0.9)
    assert bool((lo <= k / 200).all() and (k / 200 <= u).all())


@pytest.mark.slow
def test_the_upper_bound_covers_the_true_probability():
    """Over many seeded binomial draws, p <= u at least as often as the confidence says."""
    g = torch.Generator().manual_seed(0)
    for p, n in ((0.05, 50), (0.003, 400)):
        k = torch.binomial(torch.full((3000,), float(n)), torch.full((3000,), p), generator=g)
        covered = (clopper_pearson_upper(k, n, 0.95) >= p).double().mean().item()
        assert covered >= 0.95 - 3 * math.sqrt(0.95 * 0.05 / 3000), (p, n, covered)


def test_grid_rows_carry_count_bound_and_certificate():
    plant = get_plant("quadrotor")
    cfg = compose_settings("sweep", ["env.max_steps=30"])
    with torch.random.fork_rng():
        torch.manual_seed(0)
        policy = DeterministicPolicy(make_actor([-5.0, -0.5], [5.0, 0.5]))
    ics = evaluation_initial_states(plant, 40)
    rows = evaluate_gain_grid(policy, {"omega_n": [2.0, 12.0], "zeta": [0.2, 1.0]}, ics,
                              env=cfg.env, inner_loop=cfg.inner_loop, confidence=0.9,
                              target_failure=0.5)
    for r in rows:
        assert r["failure_count"] == round(r["failure_probability"] * 40)
        u = clopper_pearson_upper(r["failure_count"], 40, 0.9).item()
        assert math.isclose(r["failure_upper"], u) and r["certified"] == (u <= 0.5)
        assert list(r)[:8] == ["omega_n", "zeta", "diverged", "failure_probability",
                               "safe_probability", "failure_count", "failure_upper", "certified"]


def test_joint_level_and_zero_failure_n():
    assert pair_level(0.95, 99) == pytest.approx(1 - 0.05 / 99)
    assert pair_level(0.95, 99, "per_pair") == 0.95
    with pytest.raises(ValueError, match="region must be one of"):
        pair_level(0.95, 99, "both")
    n = zero_failure_n(pair_level(0.95, 99), 0.01)  # the ln(99/0.05)/0.01 ~ 760
    assert n == 756
    assert clopper_pearson_upper(0, n, pair_level(0.95, 99)).item() <= 0.01
    assert clopper_pearson_upper(0, n - 1, pair_level(0.95, 99)).item() > 0.01


def test_decision_thresholds_match_the_bisected_bounds():
    for n, target, alpha in ((299, 0.01, 0.05), (1000, 0.01, 0.05 / 99), (3000, 2e-3, 1e-4)):
        k_cert, k_ref = decision_thresholds(n, target, alpha)
        k = torch.arange(0, 25)
        u = clopper_pearson_upper(k, n, 1 - alpha)
        lo = clopper_pearson_lower(k, n, 1 - alpha)
        assert ((u <= target) == (k <= k_cert)).all(), (n, k_cert)
        assert ((lo > target) == (k >= k_ref)).all(), (n, k_ref)
    torch.testing.assert_close(binomial_cdf_all(40, 0.2),
                               binomial_cdf(torch.arange(41), 40, 0.2))


def test_bounds_at_a_huge_n_sum_only_the_counted_terms():
    # P(Bin(n, p) <= k) sums the terms i <= min(k, n): at n = 1e9 with 3 failures that is four
    # terms (the whole pmf would be 8 GB); Poisson(1)'s cdf at 3 is 8/3 e^-1 (to lgamma's
    # rounding at 1e9)
    assert abs(float(binomial_cdf(3, 10**9, 1e-9)) - 8 / 3 * math.exp(-1)) < 1e-6
    u = float(clopper_pearson_upper(0, 10**8, 0.95))
    assert abs(u - (1 - 0.05 ** 1e-8)) < 1e-15
    assert float(clopper_pearson_lower(2, 10**8, 0.95)) > 0
