"""The quadrotor's inner-loop error model: the discretised PD pitch loop behind the
reference-rate filter, exactly linear (``docs/spec.md`` §3), and its Lyapunov certificate.

The error state is ``xi_t = [theta_t - r_t, theta_dot_t, q_t]`` (rad, rad/s, rad/s) with
``r_t = theta*_t`` and ``q_t`` the filter's rate estimate at step ``t``; the plant's
``initial_error_state`` reads it from a closed-loop step's tensordict.
"""

from __future__ import annotations

import torch
from torch import Tensor

from cascade_rl.safety.certificate import ContractionCertificate, lyapunov_certificate
from cascade_rl.safety.certificate import to_float64 as _t

__all__ = ["error_dynamics", "analytic_alpha_beta"]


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


