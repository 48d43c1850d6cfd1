"""Safe zero-shot transfer bound (Theorem 1) for the cascade quadrotor.

Theorem 1 states that a policy trained on the reduced-order model (the inner pitch
loop replaced by ``theta = theta*``) keeps the *full-order* closed loop safe up to a
horizon ``T`` with probability

.. math::

    P(\\text{safe}) \\ge 1 - \\delta - \\frac{L}{1 - \\alpha}\\,(e_0 + \\beta D),

where

* ``delta`` is the reduced-order failure tolerance,
* ``L`` is the Lipschitz constant (in total variation) of the reduced-order transition
  kernel with respect to the inner state (see :func:`lipschitz_tv`),
* ``e_t`` is the expected inner-loop tracking error, which must satisfy the
  input-to-state contraction ``e_t <= alpha * e_{t-1} + beta * E|r_t - r_{t-1}|``
  with ``alpha in (0, 1)``,
* ``D = sum_{t>=1} E|r_t - r_{t-1}|`` is the total expected variation of the pitch
  reference ``r = theta*`` issued by the policy, and ``e_0`` the initial error.

Two ways of obtaining ``(alpha, beta)`` are provided:

* :func:`analytic_alpha_beta` -- a *certificate* from the exact linear error dynamics of
  the discretised PD pitch loop (:func:`error_dynamics`), using a discrete Lyapunov
  matrix ``P``.  The theorem is then applied with the P-norm of the full error state,
  ``e_t := E||xi_t||_P`` with ``xi_t = [theta_t - r_t, theta_dot_t, q_t]``; because
  ``|theta_t - r_t| <= c_e ||xi_t||_P`` a pitch-error Lipschitz constant ``L_theta``
  becomes ``L_P = L_theta * c_e`` and ``e_0 = sqrt(p11) |theta_0 - r_0|`` when the
  rate and filter states start at zero.
* :func:`fit_alpha_beta` -- an *empirical* fit of the scalar inequality on rollout means
  of ``|theta_t - r_t|`` (see :func:`rollout_terms`).  It only certifies the inequality
  on the data it was fit on.

:func:`transfer_bound` evaluates the right-hand side and flags vacuous bounds with an
integer code (:data:`REASONS`); :func:`certified_delta_r` inverts it to the reduced-order
tolerance needed for a target full-order failure probability.

Axis convention: gain dimensions ``[*G]`` lead, then episodes ``N``, then time ``T``.
All computations are done in ``float64``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor

__all__ = [
    "OK",
    "NO_CONTRACTION",
    "NO_NOISE",
    "NON_POSITIVE",
    "REASONS",
    "ContractionCertificate",
    "RolloutTerms",
    "TransferBound",
    "CertifiedDelta",
    "error_dynamics",
    "dlyap",
    "p_norm",
    "analytic_alpha_beta",
    "lyapunov_certificate",
    "fit_alpha_beta",
    "lipschitz_tv",
    "transfer_bound",
    "certified_delta_r",
    "reason_strings",
    "rollout_terms",
]

DTYPE = torch.float64

#: Reason code: the bound is valid (not vacuous).
OK = 0
#: Reason code: no contraction certificate (``alpha >= 1``, or a non-finite term).
NO_CONTRACTION = 1
#: Reason code: no transition noise, so ``L = inf`` and the TV argument gives nothing.
NO_NOISE = 2
#: Reason code: the bound (or the certified tolerance) is ``<= 0``.
NON_POSITIVE = 3

#: Mapping from reason code to a human-readable explanation.
REASONS: dict[int, str] = {
    OK: "ok",
    NO_CONTRACTION: "no contraction (alpha >= 1 or non-finite alpha/beta/e0/D)",
    NO_NOISE: "no transition noise (L = inf)",
    NON_POSITIVE: "bound is non-positive",
}


def _t(x: Tensor | float | Sequence[float]) -> Tensor:
    """Convert to a float64 tensor (no copy if already float64)."""
    return torch.as_tensor(x, dtype=DTYPE)


class ContractionCertificate(NamedTuple):
    """Per-gain contraction certificate of the inner-loop error dynamics.

    All fields have leading gain shape ``[*G]``. Entries where the error dynamics do not
    contract (``contracts == False``) have ``alpha = inf`` and NaN in ``P``, ``beta``,
    ``c_e`` and ``p11``. The shapes below are the PD pitch loop's (``n = 3``); from
    :func:`lyapunov_certificate` they are ``[*G, n, n]`` and ``[*G, n]``.

    Attributes:
        A: Error-state transition matrix, ``[*G, 3, 3]``.
        B: Reference-increment input vector, ``[*G, 3]`` (``B[..., 0]`` is ``-1``, per rad).
        P: Lyapunov matrix solving ``A^T P A - P = -Q``, ``[*G, 3, 3]``.
        rho: Spectral radius of ``A``, ``[*G]`` (dimensionless).
        alpha: Induced P-norm ``||A||_P``, ``[*G]``; ``< 1`` where ``contracts``.
        beta: ``||B||_P = sqrt(B^T P B)``, ``[*G]`` (P-norm units per rad of increment).
        c_e: ``sqrt(E1^T P^{-1} E1)``, ``[*G]``: ``|theta - r| <= c_e ||xi||_P`` (rad).
        p11: ``P[0, 0]``, ``[*G]``: ``||xi_0||_P = sqrt(p11) |e_0|`` if ``omega_0 = q_0 = 0``.
        contracts: Boolean ``[*G]``, true where ``rho < 1`` and ``alpha < 1``.
    """

    A: Tensor
    B: Tensor
    P: Tensor
    rho: Tensor
    alpha: Tensor
    beta: Tensor
    c_e: Tensor
    p11: Tensor
    contracts: Tensor


class RolloutTerms(NamedTuple):
    """Empirical bound terms from rollouts (see :func:`rollout_terms`).

    Attributes:
        e: Mean absolute tracking error per step, ``[*G, T]`` (rad).
        d: Mean absolute reference increment per step, ``[*G, T]`` (rad), ``d[..., 0] = 0``.
        e0: Initial mean error ``e[..., 0]``, ``[*G]`` (rad).
        D: Total reference variation ``sum_{t>=1} d[..., t]``, ``[*G]`` (rad).
    """

    e: Tensor
    d: Tensor
    e0: Tensor
    D: Tensor


class TransferBound(NamedTuple):
    """Result of :func:`transfer_bound`.

    Attributes:
        value: Lower bound on ``P(safe)``; NaN where vacuous. Broadcast shape.
        vacuous: Boolean tensor, true where the bound says nothing.
        reason: Integer (int64) tensor of codes, see :data:`REASONS`.
    """

    value: Tensor
    vacuous: Tensor
    reason: Tensor


class CertifiedDelta(NamedTuple):
    """Result of :func:`certified_delta_r`.

    Attributes:
        delta_r: Largest admissible reduced-order failure tolerance; NaN where infeasible.
        feasible: Boolean tensor, true where ``delta_r > 0``.
        reason: Integer (int64) tensor of codes, see :data:`REASONS`.
    """

    delta_r: Tensor
    feasible: Tensor
    reason: Tensor


# --------------------------------------------------------------------------------------
# Analytic certificate
# --------------------------------------------------------------------------------------


def error_dynamics(
    omega_n: Tensor | float,
    zeta: Tensor | float,
    dt: Tensor | float = 0.05,
    T_f: Tensor | float = 0.1,
) -> tuple[Tensor, Tensor]:
    """Exact linear error dynamics of the discretised PD pitch loop.

    The inner loop uses the reference filter ``q_t = a_f q_{t-1} + (1 - a_f) dr_t / dt``
    (``a_f = exp(-dt / T_f)``), the PD law ``M = -J wn^2 (theta - r) - 2 J zeta wn
    (theta_dot - q)`` and semi-implicit Euler. With ``xi_t = [theta_t - r_t,
    theta_dot_t, q_t]`` and ``dr_{t+1} = r_{t+1} - r_t`` this is exactly
    ``xi_{t+1} = A xi_t + B dr_{t+1}``, independent of the inertia ``J``.

    Args:
        omega_n: Natural frequency ``wn`` (rad/s), any shape; broadcast with the others.
        zeta: Damping ratio (dimensionless).
        dt: Control period (s).
        T_f: Reference-filter time constant (s).

    Returns:
        ``(A, B)`` with shapes ``[*G, 3, 3]`` and ``[*G, 3]`` (float64), where ``*G`` is the
        broadcast shape of the inputs.

    Examples:
        >>> A, B = error_dynamics(6.0, 0.7)
        >>> A.shape, B.shape
        (torch.Size([3, 3]), torch.Size([3]))
        >>> B.tolist()[:2]
        [-1.0, 0.0]
        >>> error_dynamics(torch.tensor([4.0, 8.0]), torch.ones(3, 1))[0].shape
        torch.Size([3, 2, 3, 3])
    """
    wn, z, h, tf = torch.broadcast_tensors(_t(omega_n), _t(zeta), _t(dt), _t(T_f))
    a_f = torch.exp(-h / tf)
    zero = torch.zeros_like(wn)
    one = torch.ones_like(wn)
    c = 2.0 * h * z * wn  # 2 dt zeta wn
    row0 = torch.stack([1.0 - h**2 * wn**2, h * (1.0 - c), h * c], dim=-1)
    row1 = torch.stack([-h * wn**2, 1.0 - c, c], dim=-1)
    row2 = torch.stack([zero, zero, a_f], dim=-1)
    A = torch.stack([row0, row1, row2], dim=-2)
    B = torch.stack([-one, zero, (1.0 - a_f) / h], dim=-1)
    return A, B


def dlyap(A: Tensor, Q: Tensor | None = None) -> Tensor:
    """Solve the discrete Lyapunov equation ``A^T P A - P = -Q`` (batched).

    Uses the row-major vectorisation ``vec(A^T P A) = K vec(P)`` with
    ``K[(i, j), (k, l)] = A[k, i] A[l, j]`` and solves ``(K - I) vec(P) = -vec(Q)`` with
    :func:`torch.linalg.solve`. The solution is symmetrised. It is unique iff no two
    eigenvalues of ``A`` multiply to 1 (in particular whenever ``rho(A) < 1``).

    Args:
        A: Square matrices ``[*G, n, n]``.
        Q: Symmetric right-hand side ``[n, n]`` or ``[*G, n, n]``; identity if ``None``.

    Returns:
        ``P`` with shape ``[*G, n, n]`` (float64).

    Examples:
        >>> A = torch.tensor([[0.5, 0.1], [0.0, 0.3]])
        >>> P = dlyap(A)
        >>> bool(torch.allclose(A.T.double() @ P @ A.double() - P, -torch.eye(2).double()))
        True
    """
    A = _t(A)
    n = A.shape[-1]
    eye = torch.eye(n, dtype=DTYPE)
    Q = eye if Q is None else _t(Q)
    batch = torch.broadcast_shapes(A.shape[:-2], Q.shape[:-2])
    A = A.expand(*batch, n, n)
    Q = Q.expand(*batch, n, n)
    K = torch.einsum("...ki,...lj->...ijkl", A, A).reshape(*batch, n * n, n * n)
    K = K - torch.eye(n * n, dtype=DTYPE)
    p = torch.linalg.solve(K, -Q.reshape(*batch, n * n, 1))
    P = p.reshape(*batch, n, n)
    return 0.5 * (P + P.transpose(-1, -2))


def p_norm(xi: Tensor, P: Tensor) -> Tensor:
    """Weighted norm ``||xi||_P = sqrt(xi^T P xi)``.

    Args:
        xi: Vectors ``[..., n]``.
        P: Positive-definite matrices ``[..., n, n]`` (broadcast with ``xi``).

    Returns:
        Norms ``[...]``.

    Examples:
        >>> float(p_norm(torch.tensor([1.0, 2.0]), 4 * torch.eye(2)))
        4.47213595499958
    """
    xi = _t(xi)
    quad = torch.einsum("...i,...ij,...j->...", xi, _t(P), xi)
    return torch.sqrt(quad.clamp_min(0.0))


def analytic_alpha_beta(
    omega_n: Tensor | float,
    zeta: Tensor | float,
    dt: Tensor | float = 0.05,
    T_f: Tensor | float = 0.1,
    Q: Tensor | None = None,
    margin: Tensor | float = 1.0,
) -> ContractionCertificate:
    """Contraction certificate ``(alpha, beta)`` of the inner loop in a Lyapunov P-norm.

    For each gain, compute ``rho(A)``; where ``rho < 1`` solve ``A^T P A - P = -Q`` and set

    * ``alpha = ||A||_P = sqrt(lambda_max(P^{-1/2} A^T P A P^{-1/2}))`` (``< 1`` since
      ``A^T P A = P - Q < P``),
    * ``beta = ||B||_P = sqrt(B^T P B)``,
    * ``c_e = sqrt(E1^T P^{-1} E1)`` so that ``|theta - r| <= c_e ||xi||_P``,
    * ``p11 = P[0, 0]`` so that ``||xi_0||_P = sqrt(p11) |e_0|`` for ``omega_0 = q_0 = 0``.

    Then ``||xi_t||_P <= alpha ||xi_{t-1}||_P + beta |r_t - r_{t-1}|`` holds pathwise, hence
    in expectation. Theorem 1 is applied with ``e_t := E||xi_t||_P``, i.e. with
    ``e_0 = sqrt(p11) |theta_0 - r_0|`` and the Lipschitz constant converted to the P-norm,
    ``L_P = L_theta * c_e`` (``L_theta`` from :func:`lipschitz_tv`, per rad of pitch).

    ``margin`` in ``(0, 1]`` selects a rate-scaled Lyapunov equation: with
    ``r = rho + margin (1 - rho)`` solve ``(A/r)^T P (A/r) - P = -Q``, so that
    ``A^T P A = r^2 (P - Q)`` and ``alpha < r``. ``margin = 1`` (default) is the plain
    equation. Note: with ``Q = I`` and ``margin = 1`` the P-norm weights rad and rad/s
    states equally; on the paper's grid this gives ``alpha`` in ``[0.977, 0.999]``, growing
    with ``wn`` (the opposite of the true decay rate ``rho``) and very loose effective
    gains ``c_e beta / (1 - alpha)``. A small margin (e.g. ``0.2``) gives ``alpha`` close
    to ``rho`` and much tighter bounds.

    Where ``rho >= 1`` the loop is not certified: ``alpha = inf``, ``contracts = False``,
    and ``P``, ``beta``, ``c_e``, ``p11`` are NaN. No exception is raised.

    Args:
        omega_n: Natural frequency (rad/s), shape broadcastable to ``[*G]``.
        zeta: Damping ratio, broadcastable to ``[*G]``.
        dt: Control period (s).
        T_f: Reference-filter time constant (s).
        Q: Positive-definite ``[3, 3]`` or ``[*G, 3, 3]`` Lyapunov weight (identity default).
        margin: Fraction of the stability margin ``1 - rho`` kept in the rate ``r``
            (dimensionless, ``(0, 1]``, broadcastable to ``[*G]``).

    Returns:
        A :class:`ContractionCertificate` with ``[*G]``-shaped fields.

    Examples:
        >>> cert = analytic_alpha_beta(torch.tensor([2.0, 6.0]), torch.tensor([0.2, 0.7]))
        >>> cert.contracts.tolist()
        [True, True]
        >>> bool((cert.alpha < 1).all()), bool(cert.alpha[0] > cert.alpha[1])
        (True, True)
        >>> cert.P.shape
        torch.Size([2, 3, 3])
        >>> tight = analytic_alpha_beta(2.0, 0.2, margin=0.2)
        >>> bool(tight.rho < tight.alpha < tight.rho + 0.2 * (1 - tight.rho))
        True
    """
    A, B = error_dynamics(omega_n, zeta, dt, T_f)
    return lyapunov_certificate(A, B, Q, margin)


def lyapunov_certificate(
    A: Tensor,
    B: Tensor,
    Q: Tensor | None = None,
    margin: Tensor | float = 1.0,
) -> ContractionCertificate:
    """The certificate of :func:`analytic_alpha_beta` for any linear error dynamics.

    ``xi_{t+1} = A xi_t + B dr_{t+1}`` with the tracked error in ``xi[..., 0]``: ``alpha``,
    ``beta``, ``c_e`` and ``p11`` as in :func:`analytic_alpha_beta`, for an ``n``-dimensional
    error state (e.g. another plant's inner loop; ``n = 3`` for the PD pitch loop).

    Args:
        A: Error-state transition matrices ``[*G, n, n]``.
        B: Reference-increment input vectors ``[*G, n]``.
        Q: Positive-definite ``[n, n]`` or ``[*G, n, n]`` Lyapunov weight (identity default).
        margin: as in :func:`analytic_alpha_beta`, in ``(0, 1]``.

    Returns:
        A :class:`ContractionCertificate` with ``[*G]``-shaped fields.

    Examples:
        >>> cert = lyapunov_certificate(torch.tensor([[0.5]]), torch.tensor([-1.0]))
        >>> round(float(cert.alpha), 4), round(float(cert.beta), 4), bool(cert.contracts)
        (0.5, 1.1547, True)
    """
    A, B = _t(A), _t(B)
    batch = A.shape[:-2]
    rho = torch.linalg.eigvals(A).abs().amax(dim=-1)
    stable = rho < 1.0
    margin = _t(margin)
    if bool(((margin <= 0) | (margin > 1)).any()):
        raise ValueError("margin must lie in (0, 1]")
    rate = torch.where(stable, rho + margin * (1.0 - rho), torch.ones_like(rho))
    # Substitute a harmless matrix where A is not Schur so the batched solve is well posed.
    A_safe = torch.where(stable[..., None, None], A, torch.zeros_like(A))
    P = dlyap(A_safe / rate[..., None, None], Q)
    w, V = torch.linalg.eigh(P)
    pd = w.amin(dim=-1) > 0.0
    w_pos = torch.where(pd[..., None], w, torch.ones_like(w))
    P_mhalf = V @ torch.diag_embed(w_pos.rsqrt()) @ V.transpose(-1, -2)
    S = P_mhalf @ A_safe.transpose(-1, -2) @ P @ A_safe @ P_mhalf
    S = 0.5 * (S + S.transpose(-1, -2))
    alpha = torch.linalg.eigvalsh(S).amax(dim=-1).clamp_min(0.0).sqrt()
    beta = p_norm(B, P)
    P_inv = V @ torch.diag_embed(1.0 / w_pos) @ V.transpose(-1, -2)
    c_e = P_inv[..., 0, 0].clamp_min(0.0).sqrt()
    p11 = P[..., 0, 0]

    contracts = stable & pd & (alpha < 1.0)
    nan = torch.full(batch, math.nan, dtype=DTYPE)
    alpha = torch.where(contracts, alpha, torch.full_like(nan, math.inf))
    beta = torch.where(contracts, beta, nan)
    c_e = torch.where(contracts, c_e, nan)
    p11 = torch.where(contracts, p11, nan)
    P = torch.where(contracts[..., None, None], P, torch.full_like(P, math.nan))
    return ContractionCertificate(A, B, P, rho, alpha, beta, c_e, p11, contracts)


# --------------------------------------------------------------------------------------
# Empirical fit
# --------------------------------------------------------------------------------------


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

    This is an empirical fit, valid on the data only; prefer :func:`analytic_alpha_beta`
    for a certificate.

    Args:
        e: Mean tracking error per step ``[*G, T]`` (rad), ``t = 0..T-1``.
        d: Mean reference increment ``[*G, T]`` (rad); ``d[..., 0]`` is ignored (0).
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


# --------------------------------------------------------------------------------------
# Lipschitz constant and the bound
# --------------------------------------------------------------------------------------


def lipschitz_tv(
    noise_std: Tensor | float,
    F_max: Tensor | float = 14.81,
    dt: Tensor | float = 0.05,
    m: Tensor | float = 1.0,
) -> Tensor:
    """Total-variation Lipschitz constant of the reduced-order kernel w.r.t. pitch.

    The pitch enters the reduced-order model through the horizontal velocity update
    ``v_{t+1} = v_t + (F sin(theta) / m) dt + w_t`` with Gaussian ``w_t ~ N(0, sigma^2)``.
    Its mean moves by at most ``F_max dt / m`` per rad, and the TV distance between two
    Gaussians with equal ``sigma`` is ``<= |Delta mu| / (sigma sqrt(2 pi))``, giving
    ``L = F_max dt / (m sigma sqrt(2 pi))`` (per rad). ``sigma = 0`` gives ``L = inf``.

    Args:
        noise_std: Velocity noise standard deviation ``sigma`` (m/s per step).
        F_max: Maximal thrust ``m g + dF_max`` (N); default ``9.81 + 5``.
        dt: Control period (s).
        m: Mass (kg).

    Returns:
        ``L`` (1/rad), broadcast shape, float64.

    Examples:
        >>> round(float(lipschitz_tv(0.1)), 4)
        2.9542
        >>> lipschitz_tv(torch.tensor([0.0, 1.0])).isinf().tolist()
        [True, False]
    """
    s = _t(noise_std)
    num = _t(F_max) * _t(dt) / (_t(m) * math.sqrt(2.0 * math.pi))
    return torch.where(s > 0, num / torch.where(s > 0, s, 1.0), math.inf)


def _penalty_and_reason(L, alpha, beta, e0, D) -> tuple[Tensor, Tensor]:
    L, alpha, beta, e0, D = torch.broadcast_tensors(_t(L), _t(alpha), _t(beta), _t(e0), _t(D))
    no_contr = ~(torch.isfinite(alpha) & (alpha < 1.0))
    no_contr |= ~(torch.isfinite(beta) & torch.isfinite(e0) & torch.isfinite(D))
    no_noise = ~torch.isfinite(L)
    penalty = L / (1.0 - alpha) * (e0 + beta * D)
    reason = torch.full(L.shape, OK, dtype=torch.int64)
    reason = torch.where(no_noise, NO_NOISE, reason)
    reason = torch.where(no_contr, NO_CONTRACTION, reason)
    return penalty, reason


def transfer_bound(
    delta: Tensor | float,
    L: Tensor | float,
    alpha: Tensor | float,
    beta: Tensor | float,
    e0: Tensor | float,
    D: Tensor | float,
) -> TransferBound:
    """Evaluate Theorem 1: ``1 - delta - L / (1 - alpha) * (e0 + beta * D)``.

    The bound is vacuous (value NaN) with reason code (checked in this priority order):

    * ``1`` (:data:`NO_CONTRACTION`): ``alpha >= 1`` or non-finite ``alpha``/``beta``/``e0``/
      ``D``;
    * ``2`` (:data:`NO_NOISE`): ``L`` is infinite (deterministic kernel);
    * ``3`` (:data:`NON_POSITIVE`): the value is ``<= 0``;
    * ``0`` (:data:`OK`): otherwise. Use :func:`reason_strings` for text.

    ``e0``, ``D`` and ``L`` must be measured in the same norm as ``alpha``/``beta``
    (see :func:`analytic_alpha_beta` for the P-norm conversion).

    Args:
        delta: Reduced-order failure tolerance (probability).
        L: TV Lipschitz constant of the reduced kernel w.r.t. the inner state (1/error unit).
        alpha: Contraction rate in ``(0, 1)``.
        beta: Input gain (error unit per rad of reference increment).
        e0: Initial expected error (error unit).
        D: Total expected reference variation (rad).

    Returns:
        :class:`TransferBound` ``(value, vacuous, reason)`` of the broadcast shape.

    Examples:
        >>> tb = transfer_bound(0.05, 0.5, 0.8, 1.0, 0.01, 0.1)
        >>> round(float(tb.value), 6), bool(tb.vacuous), int(tb.reason)
        (0.675, False, 0)
        >>> transfer_bound(0.05, torch.tensor([0.5, math.inf]), 1.2, 1.0, 0.0, 0.1).reason
        tensor([1, 1])
        >>> reason_strings(transfer_bound(0.05, math.inf, 0.5, 1.0, 0.0, 0.1).reason)
        'no transition noise (L = inf)'
    """
    penalty, reason = _penalty_and_reason(L, alpha, beta, e0, D)
    value = 1.0 - _t(delta) - penalty
    reason = reason.expand(value.shape)
    reason = torch.where((reason == OK) & ~(value > 0.0), NON_POSITIVE, reason)
    vacuous = reason != OK
    return TransferBound(torch.where(vacuous, math.nan, value), vacuous, reason)


def certified_delta_r(
    target_delta: Tensor | float,
    L: Tensor | float,
    alpha: Tensor | float,
    beta: Tensor | float,
    e0: Tensor | float,
    D: Tensor | float,
) -> CertifiedDelta:
    """Reduced-order tolerance that certifies a full-order failure probability target.

    ``P(safe) >= 1 - target_delta`` holds whenever the reduced-order policy fails with
    probability at most ``delta_r = target_delta - L / (1 - alpha) * (e0 + beta * D)``.
    Reason codes as in :func:`transfer_bound`; code ``3`` means the target is impossible
    with these terms (``delta_r <= 0``). ``delta_r`` is NaN wherever ``feasible`` is false.

    Args:
        target_delta: Desired full-order failure probability.
        L: TV Lipschitz constant (1/error unit).
        alpha: Contraction rate.
        beta: Input gain.
        e0: Initial expected error.
        D: Total expected reference variation (rad).

    Returns:
        :class:`CertifiedDelta` ``(delta_r, feasible, reason)``.

    Examples:
        >>> cd = certified_delta_r(0.3, 0.5, 0.8, 1.0, 0.01, 0.1)
        >>> round(float(cd.delta_r), 6), bool(cd.feasible)
        (0.025, True)
        >>> cd = certified_delta_r(0.2, 0.5, 0.8, 1.0, 0.01, 0.1)  # target unattainable
        >>> bool(cd.delta_r.isnan()), bool(cd.feasible), int(cd.reason)
        (True, False, 3)
    """
    penalty, reason = _penalty_and_reason(L, alpha, beta, e0, D)
    value = _t(target_delta) - penalty
    reason = reason.expand(value.shape)
    reason = torch.where((reason == OK) & ~(value > 0.0), NON_POSITIVE, reason)
    feasible = reason == OK
    return CertifiedDelta(torch.where(feasible, value, math.nan), feasible, reason)


def reason_strings(reason: Tensor | int) -> str | list:
    """Translate reason codes to text via :data:`REASONS`.

    Args:
        reason: Integer code or tensor of codes.

    Returns:
        A string for a scalar, otherwise a nested list of strings of the same shape.

    Examples:
        >>> reason_strings(torch.tensor([0, 3]))
        ['ok', 'bound is non-positive']
    """
    codes = torch.as_tensor(reason).tolist()

    def conv(c):
        return [conv(x) for x in c] if isinstance(c, list) else REASONS[int(c)]

    return conv(codes)


# --------------------------------------------------------------------------------------
# Rollout statistics
# --------------------------------------------------------------------------------------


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
        tracking_error: Pitch error ``theta_t - r_t`` (signed or absolute), ``[*G, N, T]`` (rad).
        reference: Pitch reference ``r_t = theta*_t``, ``[*G, N, T]`` (rad).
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
