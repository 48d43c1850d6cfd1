"""Safe zero-shot transfer bound (Theorem 1) for a cascade plant.

Theorem 1 states that a policy trained on the reduced-order model (the inner loop replaced by
``x = r``, its reference) keeps the *full-order* closed loop safe up to a horizon ``T`` with
probability

.. math::

    P(\\text{safe}) \\ge 1 - \\delta - \\frac{L}{1 - \\alpha}\\,(e_0 + \\beta D),

where

* ``delta`` is the reduced-order failure tolerance,
* ``L`` is the Lipschitz constant (in total variation) of the reduced-order transition
  kernel with respect to the inner state (see :func:`lipschitz_tv`),
* ``e_t`` is the expected inner-loop tracking error, which must satisfy the
  input-to-state contraction ``e_t <= alpha * e_{t-1} + beta * E|r_t - r_{t-1}|``
  with ``alpha in (0, 1)`` (a plant's certificate,
  :func:`~cascade_rl.safety.certificate.lyapunov_certificate`, or the empirical fit,
  :func:`~cascade_rl.safety.fit.fit_alpha_beta`),
* ``D = sum_{t>=1} E|r_t - r_{t-1}|`` is the total expected variation of the inner
  reference ``r`` issued by the policy, and ``e_0`` the initial error.

:func:`transfer_bound` evaluates the right-hand side and flags vacuous bounds with an
integer code (:data:`REASONS`); :func:`certified_delta_r` inverts it to the reduced-order
tolerance needed for a target full-order failure probability.

All computations are done in ``float64``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from cascade_rl.safety.certificate import to_float64 as _t

__all__ = ["OK", "NO_CONTRACTION", "NO_NOISE", "NON_POSITIVE", "REASONS", "TransferBound",
           "CertifiedDelta", "lipschitz_tv", "transfer_bound", "certified_delta_r",
           "reason_strings"]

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



def lipschitz_tv(
    noise_std: Tensor | float,
    F_max: Tensor | float,
    dt: Tensor | float,
    m: Tensor | float,
) -> Tensor:
    """Total-variation Lipschitz constant of the reduced-order kernel w.r.t. the inner state.

    The inner state enters the reduced-order model through a velocity update
    ``v_{t+1} = v_t + (F_max g(x) / m) dt + w_t`` with ``|g'| <= 1`` and Gaussian
    ``w_t ~ N(0, sigma^2)`` (the quadrotor: ``g = sin theta``, ``F_max = m g + dF_max``; a
    force-driven cart: ``g(f) = f``, ``F_max = 1``). Its mean moves by at most ``F_max dt / m``
    per unit of ``x``, and the TV distance between two Gaussians with equal ``sigma`` is
    ``<= |Delta mu| / (sigma sqrt(2 pi))``, giving ``L = F_max dt / (m sigma sqrt(2 pi))``.
    ``sigma = 0`` gives ``L = inf``.

    Args:
        noise_std: Velocity noise standard deviation ``sigma`` (per step).
        F_max: Gain of the inner state in the velocity update (the quadrotor's maximal
            thrust ``m g + dF_max``, N; a plant's ``safety.lipschitz`` passes its own).
        dt: Control period (s).
        m: Mass (kg).

    Returns:
        ``L`` (per unit of inner state), broadcast shape, float64.

    Examples:
        >>> round(float(lipschitz_tv(0.1, 9.81 + 5.0, 0.05, 1.0)), 4)
        2.9542
        >>> lipschitz_tv(torch.tensor([0.0, 1.0]), 14.81, 0.05, 1.0).isinf().tolist()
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
    (see :func:`~cascade_rl.safety.certificate.lyapunov_certificate` for the P-norm
    conversion).

    Args:
        delta: Reduced-order failure tolerance (probability).
        L: TV Lipschitz constant of the reduced kernel w.r.t. the inner state (1/error unit).
        alpha: Contraction rate in ``(0, 1)``.
        beta: Input gain (error unit per unit of reference increment).
        e0: Initial expected error (error unit).
        D: Total expected reference variation (the reference's unit).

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
        D: Total expected reference variation (the reference's unit).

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


