"""The coupling bound of the noisy closed loop (``cascade_rl.safety.coupling``, docs/certify.md).

Small and seeded: a 4-pair grid x 200 initial conditions x 60 steps of an untrained (seeded)
actor, at a few noise levels.
"""

from __future__ import annotations

import math

import pytest
import torch

from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
from cascade_rl.evaluation.grid_rows import FIGURE_KEYS, diverged_row
from cascade_rl.evaluation.rollout import evaluation_initial_states, rollout_records
from cascade_rl.plants import get_plant
from cascade_rl.plants.quadrotor import QuadrotorEnvConfig, QuadrotorInnerLoopConfig
from cascade_rl.plants.quadrotor import physics as quad
from cascade_rl.policy.file import DeterministicPolicy
from cascade_rl.policy.network import make_actor
from cascade_rl.safety.confidence import clopper_pearson_lower, clopper_pearson_upper
from cascade_rl.safety.coupling import (
    NO_MODEL_REASON,
    NO_NOISE_REASON,
    CouplingMonitor,
    coupling_bound,
    gaussian_tv,
    kl_upper,
    log_coupling_ratio,
)

QUAD = get_plant("quadrotor")
GAINS = {"omega_n": [2.0, 3.0, 6.0, 12.0], "zeta": [0.2, 0.5, 0.7, 1.0]}
N, T = 200, 60


@pytest.fixture(scope="module")
def policy():
    # an untrained, seeded actor with a small pitch bound: a gentle outer loop (small D)
    with torch.random.fork_rng():
        torch.manual_seed(0)
        actor = make_actor([-5.0, -0.1], [5.0, 0.1])
    return DeterministicPolicy(actor)


@pytest.fixture(scope="module")
def grids(policy):
    ics = evaluation_initial_states(QUAD, N, seed=7)
    out = {}
    for sigma in (0.0, 0.05, 0.2):
        out[sigma] = evaluate_gain_grid(
            policy, GAINS, ics, env=QuadrotorEnvConfig(max_steps=T, noise_std=sigma),
            inner_loop=QuadrotorInnerLoopConfig(), seed=3)
    return out


# ----------------------------------------------------------------------------- the formulas
def test_gaussian_tv_matches_numerical_integration():
    x = torch.linspace(-12.0, 12.0, 200_001, dtype=torch.float64)
    for gap, sigma in [(0.01, 0.02), (0.1, 0.05), (0.3, 0.1), (2.0, 0.5), (1e-4, 1.0)]:
        p = torch.exp(-0.5 * ((x * sigma) / sigma) ** 2)  # along the gap's direction
        q = torch.exp(-0.5 * ((x * sigma - gap) / sigma) ** 2)
        tv = 0.5 * torch.trapezoid((p - q).abs(), x) / math.sqrt(2 * math.pi)
        assert float(gaussian_tv(torch.tensor(gap), sigma)) == pytest.approx(float(tv),
                                                                              rel=1e-6, abs=1e-12)


def test_coupling_ratio_averages_to_the_tv_and_gives_the_decoupling_probability():
    # E_full[1 - min(1, k_red/k_full)] = TV, for a 2-d gap, by Monte Carlo
    g = torch.Generator().manual_seed(0)
    sigma = 0.1
    gap = torch.tensor([0.06, -0.08], dtype=torch.float64)  # |gap| = 0.1
    xi = torch.randn(400_000, 2, generator=g, dtype=torch.float64)
    one_minus_r = -torch.expm1(log_coupling_ratio(gap.expand_as(xi), xi, sigma))
    tv = float(gaussian_tv(gap.norm(), sigma))
    se = float(one_minus_r.std()) / math.sqrt(xi.shape[0])
    assert float(one_minus_r.mean()) == pytest.approx(tv, abs=4 * se)
    # a zero gap never decouples; the ratio is at most 1
    assert float(log_coupling_ratio(torch.zeros(3, 2), torch.randn(3, 2, generator=g),
                                    sigma).abs().max()) == 0.0
    assert bool((log_coupling_ratio(gap.expand_as(xi[:10]), xi[:10], sigma) <= 0).all())


def test_gaussian_tv_without_noise_is_an_indicator():
    assert gaussian_tv(torch.tensor([0.0, 1e-9, 1.0]), 0.0).tolist() == [0.0, 1.0, 1.0]


def test_kl_upper_is_valid_and_beats_hoeffding():
    torch.manual_seed(0)
    n, trials, conf = 100, 4000, 0.9
    # [0, 1] variables with mean 0.05 (a Beta(0.5, 9.5)), as the per-episode decoupling
    x = torch.distributions.Beta(0.5, 9.5).sample((trials, n)).double()
    u = kl_upper(x.mean(-1), n, conf)
    miss = float((u < 0.05).double().mean())
    assert miss <= (1 - conf) + 3 * math.sqrt(0.1 * 0.9 / trials)
    hoeffding = x.mean(-1) + math.sqrt(math.log(1 / (1 - conf)) / (2 * n))
    assert bool((u <= hoeffding + 1e-12).all()) and bool((u >= x.mean(-1)).all())
    # at mean 0 it is the zero-failure binomial bound's log(1/eps)/n order
    assert float(kl_upper(torch.tensor(0.0), 1000, 0.95)) == pytest.approx(math.log(20) / 1000,
                                                                           rel=0.01)
    assert float(kl_upper(torch.tensor(1.0), 10)) == 1.0
    with pytest.raises(ValueError):
        kl_upper(torch.tensor(0.1), 10, 1.0)


def test_coupling_bound_shapes_dtypes_and_confidence_split():
    dec = torch.rand(3, 50, generator=torch.Generator().manual_seed(0)) * 0.1
    cb = coupling_bound(torch.tensor(2), 50, dec, 3 * dec, horizon=40, confidence=0.9)
    for v in cb:
        assert v.shape == (3,)
    assert cb.bound.dtype == torch.float64 and cb.vacuous.dtype == torch.bool
    # each part at confidence 1 - (1 - 0.9)/2 = 0.95
    assert torch.allclose(cb.reduced_upper, clopper_pearson_upper(2, 50, 0.95).expand(3))
    assert torch.allclose(cb.decoupling_upper, kl_upper(dec.double().mean(-1), 50, 0.95))
    assert torch.allclose(cb.bound, 1 - cb.reduced_upper - cb.decoupling_upper)
    # a certain decoupling makes it vacuous (NaN value, flagged)
    cb1 = coupling_bound(0, 50, torch.ones(1, 50), torch.full((1, 50), 40.0), horizon=40)
    assert bool(cb1.vacuous[0]) and math.isnan(float(cb1.bound[0])) and bool(cb1.vacuous_tv[0])


# ----------------------------------------------------------------------- the quadrotor model
def test_transition_gap_is_the_physics_difference_and_recovers_the_noise(policy):
    env = QuadrotorEnvConfig(max_steps=20, noise_std=0.05)
    cl = QUAD.closed_loop_env(env, QuadrotorInnerLoopConfig(), (2, 256),
                                   {"omega_n": torch.tensor([[3.0], [8.0]]).expand(2, 256),
                                    "zeta": torch.full((2, 256), 0.5)}, seed=5)
    seen = []

    def hook(td):
        gap, residual = QUAD.transition_gap(td, env)
        assert gap.shape == residual.shape == (2, 256, 2) and gap.dtype == torch.float32
        # the gap is the difference of the two noise-free outer steps (spec §1)
        s, a = td.get("outer_state"), td.get("action")
        thrust = 9.81 + a[..., :1].clamp(-5, 5)
        ref = a[..., 1:].clamp(-0.5, 0.5)
        p = quad.QuadrotorParams()
        full = quad.outer_step(s.double(), thrust.double(), td.get("inner_state")[..., :1].double(),
                               p)
        red = quad.outer_step(s.double(), thrust.double(), ref.double(), p)
        assert torch.allclose(gap.double(), (full - red)[..., [1, 3]], atol=1e-6)
        seen.append(residual.double() / 0.05)

    ics = evaluation_initial_states(QUAD, 256, seed=1)
    rollout_records(cl, policy, ics.expand(2, 256, 4), plant=QUAD, steps=20, step_hook=hook)
    xi = torch.stack(seen).reshape(-1, 2)
    assert len(seen) == 20
    assert float(xi.mean(0).abs().max()) < 0.05 and float((xi.std(0) - 1).abs().max()) < 0.05


# ------------------------------------------------------------------------------- the grid
def test_rows_carry_the_coupling_keys(grids):
    for rows in grids.values():
        assert [list(r) for r in rows] == [["omega_n", "zeta", *FIGURE_KEYS,
                                            "reduced_failure_probability", "reduced_return",
                                            "reduced_final_distance"]] * len(GAINS["zeta"])


def test_coupling_bound_is_vacuous_without_noise(grids):
    for r in grids[0.0]:
        assert r["bound_coupling_vacuous"] and r["bound_coupling"] is None
        assert r["bound_coupling_reason"] == NO_NOISE_REASON == r["bound_tv_reason"]
        assert r["decoupling"] is None and r["tv_sum"] is None
    row = diverged_row({"omega_n": 6.0, "zeta": 0.5}, env=QuadrotorEnvConfig(noise_std=0.1),
                         inner_loop=QuadrotorInnerLoopConfig(), delta=0.025, margin=0.2)
    assert row["bound_coupling_vacuous"] and "diverged" in row["bound_coupling_reason"]


def test_coupling_bound_never_exceeds_the_monte_carlo_safety_lower_bound(grids):
    # a seeded statistical check: both are lower confidence bounds on the same P(safe) from
    # two samples (the reduced model's, the closed loop's); where the decoupling term is
    # negligible (larger noise, see test_..._upper_bound) the two are close and either may be
    # the larger one (docs/certify.md)
    rows = grids[0.05]
    assert any(not r["bound_coupling_vacuous"] for r in rows)
    for r in rows:
        mc_lower = 1.0 - r["failure_upper"]  # Clopper–Pearson lower bound of P(safe), 95 %
        for key in ("bound_coupling", "bound_tv"):  # the routes with their sampling error
            if r[key] is not None:
                assert r[key] <= mc_lower, (key, r)


@pytest.mark.parametrize("sigma", [0.05, 0.2])
def test_coupling_bound_is_below_the_monte_carlo_safety_upper_bound(grids, sigma):
    # a valid lower bound on P(safe) must not exceed a valid upper confidence bound on it
    rows = grids[sigma]
    assert all(not r["bound_coupling_vacuous"] for r in rows)
    for r in rows:
        k = torch.tensor(r["failure_count"])
        mc_upper = 1.0 - float(clopper_pearson_lower(k, N, 0.95))
        assert r["bound_coupling"] <= mc_upper, r
        assert 0.0 <= r["decoupling"] <= r["decoupling_upper"] <= 1.0
        assert r["reduced_failure_upper"] >= r["reduced_failure_probability"]


@pytest.mark.parametrize("sigma", [0.05, 0.2])
def test_exact_tv_route_is_at_least_as_tight_as_the_analytic_and_fitted_routes(grids, sigma):
    # on the same footing (point estimates, the same delta): TV_t <= L |theta_t - theta*_t| on
    # every step, and the contraction bounds the summed error, so this holds in-sample exactly
    compared = 0
    for r in grids[sigma]:
        for key in ("bound", "bound_fit"):
            if r[key] is not None:
                compared += 1
                assert r["bound_tv_point"] is not None and r["bound_tv_point"] >= r[key] - 1e-12
        if r["bound_tv_point"] is not None:
            assert r["bound_tv_point"] == pytest.approx(1 - r["delta_bound"] - r["tv_sum"])
    assert compared > 0


def test_monitor_requires_noise_and_accumulates_float64():
    with pytest.raises(ValueError):
        CouplingMonitor(lambda td: None, 0.0)
    m = CouplingMonitor(lambda td: (torch.full((2, 3, 2), 0.01), torch.zeros(2, 3, 2)), 0.1)
    for _ in range(4):
        m(None)
    assert m.tv_sum.shape == (2, 3) and m.tv_sum.dtype == torch.float64 and m.steps == 4
    tv = float(gaussian_tv(torch.tensor(0.01 * math.sqrt(2)), 0.1))
    assert float(m.tv_sum[0, 0]) == pytest.approx(4 * tv, rel=1e-6)
    # xi = 0: r = exp(-|u|^2 / 2) per step
    assert float(m.decoupling[0, 0]) == pytest.approx(1 - math.exp(-4 * 0.5 * 2 * 0.1 ** 2),
                                                      rel=1e-5)
    # float32 inputs give the float64 reference functions' values
    g = torch.Generator().manual_seed(0)
    gap, res = 0.02 * torch.randn(5, 2, generator=g), 0.1 * torch.randn(5, 2, generator=g)
    m32 = CouplingMonitor(lambda td: (gap, res), 0.1)
    m32(None)
    assert torch.allclose(m32.tv_sum, gaussian_tv(gap.double().norm(dim=-1), 0.1), rtol=1e-5)
    assert torch.allclose(m32.log_coupled, log_coupling_ratio(gap.double(), res.double() / 0.1,
                                                              0.1), rtol=1e-4, atol=1e-7)
    off = CouplingMonitor(lambda td: None, 0.1)
    off(None)
    assert not off.available


def test_a_plant_without_a_transition_gap_reports_why():
    from cascade_rl.plants.motor_cart import MotorCartEnvConfig, MotorCartInnerLoopConfig

    cart = get_plant("motor_cart")
    low, high = cart.action_bounds(MotorCartEnvConfig())
    with torch.random.fork_rng():
        torch.manual_seed(0)
        actor = make_actor(low, high, **cart.network_kwargs())
    rows = evaluate_gain_grid(DeterministicPolicy(actor), {"k_p": [2.0], "k_i": [1.0]},
                              evaluation_initial_states(cart, 4),
                              env=MotorCartEnvConfig(max_steps=5, noise_std=0.1),
                              inner_loop=MotorCartInnerLoopConfig())
    assert rows[0]["bound_coupling_vacuous"] and rows[0]["bound_coupling_reason"] == NO_MODEL_REASON
