"""The Lyapunov contraction certificate of a linear inner-loop error model.

A plant declares its inner loop's exact error dynamics ``xi_{t+1} = A xi_t + B (r_{t+1} - r_t)``
(``docs/new_plant.md``, "Conventions"); :func:`lyapunov_certificate` turns them into the
``(alpha, beta)`` of the contraction ``||xi_t||_P <= alpha ||xi_{t-1}||_P + beta |r_t - r_{t-1}|``
that Theorem 1 (:mod:`cascade_rl.safety.theorem`) needs, in the norm of a discrete Lyapunov
matrix ``P`` (:func:`dlyap`). The tracked error is ``xi[..., 0]``, so
``|x - r| <= c_e ||xi||_P``.

Axis convention: gain dimensions ``[*G]`` lead. All computations are done in ``float64``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor

__all__ = ["DTYPE", "to_float64", "ContractionCertificate", "dlyap", "p_norm",
           "lyapunov_certificate"]

DTYPE = torch.float64


def to_float64(x: Tensor | float | Sequence[float]) -> Tensor:
    """Convert to a float64 tensor (no copy if already float64)."""
    return torch.as_tensor(x, dtype=DTYPE)


_t = to_float64


class ContractionCertificate(NamedTuple):
    """Per-gain contraction certificate of the inner-loop error dynamics.

    All fields have leading gain shape ``[*G]``. Entries where the error dynamics do not
    contract (``contracts == False``) have ``alpha = inf`` and NaN in ``P``, ``beta``,
    ``c_e`` and ``p11``. For an ``n``-dimensional error state (the quadrotor's PD pitch loop:
    ``n = 3``; the PI loops: ``n = 2``):

    Attributes:
        A: Error-state transition matrix, ``[*G, n, n]``.
        B: Reference-increment input vector, ``[*G, n]`` (per unit of reference increment).
        P: Lyapunov matrix solving ``A^T P A - P = -Q``, ``[*G, n, n]``.
        rho: Spectral radius of ``A``, ``[*G]`` (dimensionless).
        alpha: Induced P-norm ``||A||_P``, ``[*G]``; ``< 1`` where ``contracts``.
        beta: ``||B||_P = sqrt(B^T P B)``, ``[*G]`` (P-norm units per unit of increment).
        c_e: ``sqrt(E1^T P^{-1} E1)``, ``[*G]``: ``|x - r| <= c_e ||xi||_P`` (the tracking
            error's unit).
        p11: ``P[0, 0]``, ``[*G]``: ``||xi_0||_P = sqrt(p11) |e_0|`` if the other entries of
            ``xi_0`` are 0.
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



def lyapunov_certificate(
    A: Tensor,
    B: Tensor,
    Q: Tensor | None = None,
    margin: Tensor | float = 1.0,
) -> ContractionCertificate:
    """Contraction certificate ``(alpha, beta)`` of linear error dynamics in a Lyapunov P-norm.

    For ``xi_{t+1} = A xi_t + B dr_{t+1}`` with the tracked error in ``xi[..., 0]``, per gain:
    ``rho(A)``; where ``rho < 1`` solve ``A^T P A - P = -Q`` and set

    * ``alpha = ||A||_P = sqrt(lambda_max(P^{-1/2} A^T P A P^{-1/2}))`` (``< 1`` since
      ``A^T P A = P - Q < P``),
    * ``beta = ||B||_P = sqrt(B^T P B)``,
    * ``c_e = sqrt(E1^T P^{-1} E1)`` so that ``|x - r| <= c_e ||xi||_P``,
    * ``p11 = P[0, 0]``.

    Then ``||xi_t||_P <= alpha ||xi_{t-1}||_P + beta |r_t - r_{t-1}|`` holds pathwise, hence
    in expectation; Theorem 1 is applied with ``e_t := E||xi_t||_P`` and the Lipschitz
    constant converted to the P-norm, ``L_P = L c_e``. ``margin`` in ``(0, 1]`` selects a
    rate-scaled equation: with ``r = rho + margin (1 - rho)`` solve
    ``(A/r)^T P (A/r) - P = -Q``, so that ``alpha < r`` (``margin = 1``: the plain equation;
    a small margin gives ``alpha`` close to ``rho`` and tighter bounds). Where ``rho >= 1``:
    ``alpha = inf``, ``contracts = False``, NaN ``P``, ``beta``, ``c_e``, ``p11``.

    Args:
        A: Error-state transition matrices ``[*G, n, n]``.
        B: Reference-increment input vectors ``[*G, n]``.
        Q: Positive-definite ``[n, n]`` or ``[*G, n, n]`` Lyapunov weight (identity default).
        margin: fraction of the stability margin ``1 - rho`` kept in the rate, in ``(0, 1]``.

    Raises:
        ValueError: ``margin`` outside ``(0, 1]``.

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


