"""Tests for the Theorem-1 modules: cascade_rl.safety.certificate, .fit, .theorem, and the
quadrotor's error model (cascade_rl.plants.quadrotor.error_dynamics) they are checked on."""

from __future__ import annotations

import math

import pytest
import torch

from cascade_rl.plants.quadrotor.error_dynamics import analytic_alpha_beta, error_dynamics
from cascade_rl.safety.certificate import dlyap, p_norm
from cascade_rl.safety.fit import fit_alpha_beta, rollout_terms
from cascade_rl.safety.theorem import (
    NO_CONTRACTION,
    NO_NOISE,
    NON_POSITIVE,
    OK,
    certified_delta_r,
    lipschitz_tv,
    reason_strings,
    transfer_bound,
)

DT = 0.05
T_F = 0.1
F64 = torch.float64
# The paper's gain grid.
GRID_WN = torch.arange(2.0, 13.0, dtype=F64)  # 2, 3, ..., 12 rad/s
GRID_ZETA = torch.linspace(0.2, 1.0, 9, dtype=F64)  # 0.2, 0.3, ..., 1.0


def grid():
    return torch.meshgrid(GRID_WN, GRID_ZETA, indexing="ij")


def simulate_pitch_loop(r, wn, zeta, J=0.02, theta0=0.0, omega0=0.0, dt=DT, T_f=T_F):
    """Scalar simulation of the filtered PD pitch loop; returns xi_t = [e_t, omega_t, q_t]."""
    a_f = math.exp(-dt / T_f)
    kp, kd = J * wn**2, 2.0 * J * zeta * wn
    theta, omega, q = float(theta0), float(omega0), 0.0  # q_{-1} = 0
    r_prev = float(r[0])  # r_{-1} = r_0
    xs = []
    for rt in r.tolist():
        q = a_f * q + (1.0 - a_f) * (rt - r_prev) / dt
        xs.append([theta - rt, omega, q])
        M = -kp * (theta - rt) - kd * (omega - q)
        omega = omega + M / J * dt
        theta = theta + omega * dt
        r_prev = rt
    return torch.tensor(xs, dtype=F64)


def matrix_recursion(A, B, xi0, r):
    xs = [xi0]
    dr = r[1:] - r[:-1]
    for k in range(len(dr)):
        xs.append(A @ xs[-1] + B * dr[k])
    return torch.stack(xs)


# --------------------------------------------------------------------------------------
# Error dynamics
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("wn,zeta,J", [(2.0, 0.2, 0.02), (6.0, 0.7, 0.5), (12.0, 1.0, 3.0)])
def test_matrix_recursion_matches_scalar_simulation(wn, zeta, J):
    g = torch.Generator().manual_seed(0)
    r = 0.3 * torch.randn(200, generator=g, dtype=F64).cumsum(0) * 0.1
    xs = simulate_pitch_loop(r, wn, zeta, J=J, theta0=0.05, omega0=-0.3)
    A, B = error_dynamics(wn, zeta)
    xm = matrix_recursion(A, B, xs[0], r)
    assert xs[0, 2] == 0.0
    torch.testing.assert_close(xm, xs, rtol=0, atol=1e-10)


def test_error_dynamics_matrix_entries_and_broadcast():
    A, B = error_dynamics(torch.tensor([4.0, 8.0]), torch.tensor([[0.5], [1.0], [0.2]]))
    assert A.shape == (3, 2, 3, 3) and B.shape == (3, 2, 3) and A.dtype == F64
    wn, z = 8.0, 0.2
    a_f = math.exp(-DT / T_F)
    c = 2 * DT * z * wn
    expected = torch.tensor(
        [
            [1 - DT**2 * wn**2, DT * (1 - c), DT * c],
            [-DT * wn**2, 1 - c, c],
            [0.0, 0.0, a_f],
        ],
        dtype=F64,
    )
    torch.testing.assert_close(A[2, 1], expected)
    torch.testing.assert_close(B[2, 1], torch.tensor([-1.0, 0.0, (1 - a_f) / DT], dtype=F64))


# --------------------------------------------------------------------------------------
# Lyapunov certificate
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("margin", [1.0, 0.2])
def test_lyapunov_solution_residual_and_positive_definite(margin):
    W, Z = grid()
    cert = analytic_alpha_beta(W, Z, margin=margin)
    assert cert.contracts.all()
    r = cert.rho + margin * (1 - cert.rho)
    As = cert.A / r[..., None, None]
    eye = torch.eye(3, dtype=F64)
    resid = As.mT @ cert.P @ As - cert.P + eye
    assert resid.abs().max() < 1e-9
    torch.testing.assert_close(cert.P, cert.P.mT)
    assert torch.linalg.eigvalsh(cert.P).min() > 0


def test_dlyap_custom_q():
    A, _ = error_dynamics(5.0, 0.6)
    Q = torch.diag(torch.tensor([1.0, 0.1, 0.01], dtype=F64))
    P = dlyap(A, Q)
    assert (A.T @ P @ A - P + Q).abs().max() < 1e-9
    cert = analytic_alpha_beta(5.0, 0.6, Q=Q)
    torch.testing.assert_close(cert.P, P)


def test_alpha_lt_one_on_paper_grid():
    W, Z = grid()
    cert = analytic_alpha_beta(W, Z)
    assert cert.contracts.all()
    assert (cert.rho < 1).all()
    # The induced norm bounds the spectral radius from above.
    assert (cert.rho <= cert.alpha + 1e-12).all() and (cert.alpha < 1).all()
    assert torch.isfinite(cert.beta).all() and (cert.beta > 0).all()
    assert (cert.c_e > 0).all() and (cert.p11 > 0).all()
    # c_e is the tight constant for |e| <= c_e ||xi||_P: attained at xi = P^{-1} E1.
    xi = torch.linalg.solve(cert.P, torch.tensor([1.0, 0.0, 0.0], dtype=F64).expand(W.shape + (3,)))
    torch.testing.assert_close(xi[..., 0].abs(), cert.c_e * p_norm(xi, cert.P))


def test_alpha_grows_toward_one_for_small_wn_zeta():
    W, Z = grid()
    # The decay rate rho and a rate-scaled certificate grow toward 1 as wn*zeta shrinks.
    for m in (0.5, 0.2):
        cert = analytic_alpha_beta(W, Z, margin=m)
        a = cert.alpha
        assert a.argmax() == 0  # wn=2, zeta=0.2: the smallest wn*zeta of the grid
        assert cert.rho.argmax() == 0
        assert (a[1:, 0] < a[:-1, 0]).all()  # zeta = 0.2, increasing wn
        assert (a[0, 1:-1] < a[0, :-2]).all()  # wn = 2, zeta 0.2..0.9
        ranks_p = (W * Z).flatten().argsort().argsort().to(F64)
        ranks_a = a.flatten().argsort().argsort().to(F64)
        assert torch.corrcoef(torch.stack([ranks_p, ranks_a]))[0, 1] < -0.8
    # Far below the grid, alpha -> 1 monotonically.
    wn = torch.tensor([2.0, 1.0, 0.5, 0.25], dtype=F64)
    a = analytic_alpha_beta(wn, 0.2, margin=0.2).alpha
    assert (a[1:] > a[:-1]).all() and a[-1] > 0.99 and (a < 1).all()
    a = analytic_alpha_beta(wn[1:], 0.2).alpha  # Q = I is only monotone for wn <= 2
    assert (a[1:] > a[:-1]).all() and a[-1] > 0.99 and (a < 1).all()
    # Default Q = I: alpha still decreases with zeta at fixed wn.
    a = analytic_alpha_beta(W, Z).alpha
    assert (a[:, 1:] < a[:, :-1]).all()


def test_margin_tightens_alpha():
    cert = analytic_alpha_beta(GRID_WN, 0.5, margin=0.2)
    assert (cert.alpha < cert.rho + 0.2 * (1 - cert.rho)).all()
    assert (cert.alpha < analytic_alpha_beta(GRID_WN, 0.5).alpha).all()
    with pytest.raises(ValueError):
        analytic_alpha_beta(2.0, 0.5, margin=0.0)


def test_non_contracting_gains_are_flagged_not_raised():
    cert = analytic_alpha_beta(torch.tensor([6.0, 30.0, 12.0]), torch.tensor([0.7, 1.0, 2.0]))
    assert cert.contracts.tolist() == [True, False, False]
    assert (cert.rho[1:] >= 1).all()
    assert torch.isinf(cert.alpha[1:]).all() and torch.isnan(cert.beta[1:]).all()
    assert torch.isnan(cert.P[1:]).all() and torch.isfinite(cert.P[0]).all()
    tb = transfer_bound(0.01, 1.0, cert.alpha, cert.beta, 0.0, 0.1)
    assert tb.reason.tolist()[1:] == [NO_CONTRACTION, NO_CONTRACTION]


@pytest.mark.parametrize("margin", [1.0, 0.2])
@pytest.mark.parametrize("wn,zeta", [(2.0, 0.2), (5.0, 0.5), (12.0, 1.0), (12.0, 0.2)])
def test_step_response_decays_like_alpha_power(wn, zeta, margin):
    step = 0.2
    T = 300
    r = torch.full((T,), step, dtype=F64)  # constant after the step at t=0
    xs = simulate_pitch_loop(r, wn, zeta, theta0=0.0)
    cert = analytic_alpha_beta(wn, zeta, margin=margin)
    # e0 equals the reference step size (via the rollout bookkeeping).
    terms = rollout_terms(xs[None, :, 0], r[None])
    assert terms.e0.item() == pytest.approx(step)
    assert terms.D.item() == 0.0
    n = p_norm(xs, cert.P)
    assert n[0].item() == pytest.approx(math.sqrt(cert.p11.item()) * step, rel=1e-12)
    envelope = cert.alpha ** torch.arange(T, dtype=F64) * n[0]
    assert (n <= envelope * (1 + 1e-10) + 1e-14).all()
    assert (xs[:, 0].abs() <= cert.c_e * n * (1 + 1e-10) + 1e-14).all()
    assert n[-1] < 1e-2 * n[0]


@pytest.mark.parametrize("margin", [1.0, 0.2])
@pytest.mark.parametrize("wn,zeta", [(2.0, 0.2), (6.0, 0.7), (12.0, 1.0)])
def test_random_reference_iss_bound(wn, zeta, margin):
    g = torch.Generator().manual_seed(1)
    T = 250
    r = (0.05 * torch.randn(T, generator=g, dtype=F64)).cumsum(0)
    r[100:130] = r[99]  # a flat stretch
    xs = simulate_pitch_loop(r, wn, zeta, theta0=0.1, omega0=0.5)
    cert = analytic_alpha_beta(wn, zeta, margin=margin)
    a, b = cert.alpha.item(), cert.beta.item()
    n = p_norm(xs, cert.P)
    dr = torch.zeros(T, dtype=F64)
    dr[1:] = (r[1:] - r[:-1]).abs()
    # Recursive form and closed form: ||xi_t|| <= a^t ||xi_0|| + b sum_{l<=t} a^{t-l} |dr_l|.
    assert (n[1:] <= a * n[:-1] + b * dr[1:] + 1e-12).all()
    bound = torch.empty(T, dtype=F64)
    acc = n[0].clone()
    bound[0] = acc
    for t in range(1, T):
        acc = a * acc + b * dr[t]
        bound[t] = acc
    assert (n <= bound * (1 + 1e-10) + 1e-12).all()


# --------------------------------------------------------------------------------------
# Empirical fit
# --------------------------------------------------------------------------------------


def _synthetic(alpha, beta, T=120, seed=0, noise=False, e0=0.0):
    g = torch.Generator().manual_seed(seed)
    d = 0.05 * torch.rand(T, generator=g, dtype=F64)
    d[0] = 0.0
    d[40:60] = 0.0  # pure-decay phases pin alpha from below
    d[90:100] = 0.0
    u = torch.rand(T, generator=g, dtype=F64) if noise else torch.ones(T, dtype=F64)
    e = torch.empty(T, dtype=F64)
    e[0] = e0
    for t in range(1, T):
        e[t] = alpha * e[t - 1] + beta * d[t] * u[t]
    return e, d


def _holds(e, d, alpha, beta):
    return bool(
        (e[..., 1:] <= alpha[..., None] * e[..., :-1] + beta[..., None] * d[..., 1:] + 1e-12).all()
    )


def test_fit_recovers_alpha_exact_recursion():
    e, d = _synthetic(0.8995, 2.0)
    alpha, beta = fit_alpha_beta(e, d)
    assert alpha.shape == () and _holds(e, d, alpha, beta)
    assert alpha.item() == pytest.approx(0.9, abs=1e-9)  # next grid point above 0.8995
    assert beta.item() == pytest.approx(2.0, rel=1e-6)


def test_fit_noisy_batched():
    pairs = [(0.7, 1.0), (0.85, 3.0), (0.95, 0.5)]
    es, ds = zip(*[_synthetic(a, b, seed=i, noise=True, e0=0.05) for i, (a, b) in enumerate(pairs)])
    e, d = torch.stack(es), torch.stack(ds)  # [G=3, T]
    alpha, beta = fit_alpha_beta(e, d)
    assert alpha.shape == (3,) and _holds(e, d, alpha, beta)
    true_a = torch.tensor([a for a, _ in pairs], dtype=F64)
    assert (alpha >= true_a - 1e-3).all()  # decay phases forbid a faster rate
    assert ((alpha - true_a).abs() < 0.05).all()
    # The fitted pair is at least as good as the true one for the penalty it minimises.
    D = d[:, 1:].sum(-1)
    pen_fit = (e[:, 0] + beta * D) / (1 - alpha)
    pen_true = (e[:, 0] + torch.tensor([b for _, b in pairs], dtype=F64) * D) / (1 - true_a)
    assert (pen_fit <= pen_true * 1.01).all()


def test_fit_infeasible_and_edge_cases():
    e = torch.tensor([[0.1, 0.2, 0.3], [0.3, 0.2, 0.1]], dtype=F64)
    d = torch.zeros(2, 3, dtype=F64)
    alpha, beta = fit_alpha_beta(e, d)
    assert torch.isinf(alpha[0]) and torch.isinf(beta[0])  # grows with no reference motion
    assert torch.isfinite(alpha[1]) and beta[1] == 0.0 and _holds(e[1:], d[1:], alpha[1:], beta[1:])
    # Custom grid.
    a2, _ = fit_alpha_beta(e[1], d[1], alphas=[0.5, 0.9, 0.99])
    assert a2.item() == 0.9


# --------------------------------------------------------------------------------------
# Lipschitz constant and the bound
# --------------------------------------------------------------------------------------


def test_lipschitz_tv():
    assert lipschitz_tv(0.0, 14.81, 0.05, 1.0).item() == math.inf
    val = lipschitz_tv(0.2, 14.81, 0.05, 1.0)
    assert val.item() == pytest.approx(14.81 * 0.05 / (0.2 * math.sqrt(2 * math.pi)))
    v = lipschitz_tv(torch.tensor([0.0, 0.1, 0.2]), F_max=9.81 + 5.0, dt=0.05, m=2.0)
    assert torch.isinf(v[0]) and v[1].item() == pytest.approx(2 * v[2].item())
    assert v[1].item() == pytest.approx(14.81 * 0.05 / (2.0 * 0.1 * math.sqrt(2 * math.pi)))


def test_transfer_bound_value_and_codes():
    tb = transfer_bound(0.05, 0.5, 0.8, 1.0, 0.01, 0.1)
    assert not tb.vacuous and tb.reason.item() == OK
    assert tb.value.item() == pytest.approx(1 - 0.05 - 0.5 / 0.2 * (0.01 + 1.0 * 0.1))
    tb = transfer_bound(
        0.05,
        torch.tensor([0.5, 0.5, 0.5, math.inf, 10.0, math.inf, 0.0]),
        torch.tensor([0.8, 1.0, math.inf, 0.8, 0.8, 1.5, 0.9]),
        1.0,
        0.01,
        0.1,
    )
    assert tb.reason.tolist() == [
        OK,
        NO_CONTRACTION,
        NO_CONTRACTION,
        NO_NOISE,
        NON_POSITIVE,
        NO_CONTRACTION,
        OK,
    ]
    assert tb.vacuous.tolist() == [False, True, True, True, True, True, False]
    assert torch.isnan(tb.value[1:6]).all()
    assert tb.value[-1].item() == pytest.approx(0.95)  # L = 0: only delta remains
    assert reason_strings(tb.reason)[3] == "no transition noise (L = inf)"
    # value exactly zero is vacuous; nan alpha (failed fit) is "no contraction".
    assert transfer_bound(0.5, 1.0, 0.5, 0.0, 0.25, 0.0).reason.item() == NON_POSITIVE
    assert transfer_bound(0.05, 1.0, math.nan, 1.0, 0.0, 0.1).reason.item() == NO_CONTRACTION
    # Broadcasting over gain dims.
    tb = transfer_bound(torch.tensor([0.01, 0.02]), 0.1, torch.full((3, 1), 0.9), 1.0, 0.0, 0.1)
    assert tb.value.shape == (3, 2) and tb.reason.shape == (3, 2)


def test_certified_delta_r():
    cd = certified_delta_r(0.3, 0.5, 0.8, 1.0, 0.01, 0.1)
    assert cd.feasible and cd.reason.item() == OK
    assert cd.delta_r.item() == pytest.approx(0.3 - 2.5 * 0.11)
    # Consistent with transfer_bound: delta = delta_r gives exactly 1 - target.
    tb = transfer_bound(cd.delta_r, 0.5, 0.8, 1.0, 0.01, 0.1)
    assert tb.value.item() == pytest.approx(0.7)
    # Impossible targets are flagged clearly.
    cd = certified_delta_r(torch.tensor([0.2, 0.27, 0.5]), 0.5, 0.8, 1.0, 0.01, 0.1)
    assert cd.feasible.tolist() == [False, False, True]
    assert cd.reason.tolist() == [NON_POSITIVE, NON_POSITIVE, OK]
    assert torch.isnan(cd.delta_r[:2]).all()
    assert certified_delta_r(0.3, math.inf, 0.8, 1.0, 0.0, 0.1).reason.item() == NO_NOISE
    assert certified_delta_r(0.3, 0.5, 1.0, 1.0, 0.0, 0.1).reason.item() == NO_CONTRACTION


# --------------------------------------------------------------------------------------
# Rollout statistics and end-to-end
# --------------------------------------------------------------------------------------


def test_rollout_terms_shapes_and_values():
    g = torch.Generator().manual_seed(2)
    err = torch.randn(4, 3, 5, 7, generator=g, dtype=F64)  # [*G=(4,3), N=5, T=7]
    ref = torch.randn(4, 3, 5, 7, generator=g, dtype=F64)
    terms = rollout_terms(err, ref)
    assert terms.e.shape == (4, 3, 7) and terms.d.shape == (4, 3, 7)
    assert terms.e0.shape == (4, 3) and terms.D.shape == (4, 3)
    torch.testing.assert_close(terms.e, err.abs().mean(-2))
    assert (terms.d[..., 0] == 0).all()
    torch.testing.assert_close(terms.d[..., 1:], (ref[..., 1:] - ref[..., :-1]).abs().mean(-2))
    torch.testing.assert_close(terms.D, terms.d.sum(-1))
    torch.testing.assert_close(terms.e0, terms.e[..., 0])


def test_rollout_terms_mask():
    err = torch.tensor([[1.0, 2.0, 3.0], [3.0, 4.0, 5.0]], dtype=F64)  # [N=2, T=3]
    ref = torch.tensor([[0.0, 1.0, 3.0], [0.0, 2.0, 2.0]], dtype=F64)
    mask = torch.tensor([[True, True, True], [True, True, False]])
    terms = rollout_terms(err, ref, mask=mask)
    assert terms.e.tolist() == [2.0, 3.0, 3.0]
    assert terms.d.tolist() == [0.0, 1.5, 2.0]
    assert terms.D.item() == 3.5
    all_off = rollout_terms(err, ref, mask=torch.tensor([[True, True, False]] * 2))
    assert math.isnan(all_off.e[2].item()) and all_off.D.item() == 1.5
    alpha, beta = fit_alpha_beta(all_off.e, all_off.d)  # NaN steps are skipped
    assert torch.isfinite(alpha)


def test_end_to_end_simulated_rollouts():
    """Simulate episodes, compute terms, fit, and evaluate both bounds."""
    wn, zeta = 6.0, 0.7
    g = torch.Generator().manual_seed(3)
    N, T = 8, 100
    refs = 0.02 * torch.randn(N, T, generator=g, dtype=F64).cumsum(-1)
    refs[:, 0] = 0.1
    xs = torch.stack([simulate_pitch_loop(refs[i], wn, zeta) for i in range(N)])  # [N, T, 3]
    terms = rollout_terms(xs[..., 0], refs)
    alpha, beta = fit_alpha_beta(terms.e, terms.d)
    assert _holds(terms.e, terms.d, alpha, beta)
    L = lipschitz_tv(0.5, 9.81 + 5.0, 0.05, 1.0)
    emp = transfer_bound(0.01, L, alpha, beta, terms.e0, terms.D)
    assert emp.value.shape == ()
    # Analytic route in the P-norm.
    cert = analytic_alpha_beta(wn, zeta, margin=0.2)
    e_p = p_norm(xs, cert.P).mean(0)
    assert e_p[0].item() == pytest.approx(math.sqrt(cert.p11.item()) * terms.e0.item())
    assert (e_p[1:] <= cert.alpha * e_p[:-1] + cert.beta * terms.d[1:] + 1e-12).all()
    ana = transfer_bound(0.01, L * cert.c_e, cert.alpha, cert.beta, e_p[0], terms.D)
    assert ana.reason.item() in (OK, NON_POSITIVE)
