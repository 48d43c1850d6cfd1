"""Reference-variation control (:class:`ConstraintConfig`) and certified training
(:class:`SafetyConfig`) of ``train`` (``docs/certify.md``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cascade_rl.config.checks import check_choice, check_range
from cascade_rl.config.common import check_dual_ascent

__all__ = ["CONSTRAINT_KINDS", "ConstraintConfig", "NO_NOISE_CERTIFICATE", "SafetyConfig"]

_range, _choice = check_range, check_choice

#: ``constraint.kind``: no reference-variation control, a Lagrangian constraint, a fixed penalty.
CONSTRAINT_KINDS = ("none", "lagrangian", "penalty")


@dataclass
class ConstraintConfig:
    """Reference-variation control in training (``docs/certify.md``): the inner reference's
    ``D = E sum_{t>=1} |r_t - r_{t-1}|`` (the reference's unit per episode; the quadrotor's
    ``r = theta*`` in rad) of Theorem 1.

    ``kind="lagrangian"``: a second constraint ``D <= d_max`` with its own multiplier
    ``lambda_2`` (dual ascent with ``lambda_0``/``lr``/``lr_up``/``lambda_max``);
    ``kind="penalty"``: a fixed coefficient ``coeff`` instead. ``penalize`` is where the term
    acts: ``reward`` (penalised reward ``reward - lambda_1 c - lambda_2 |r_t - r_{t-1}|``
    on the collected, sampled references) or ``policy`` (``lambda_2 T mean_t |r(s_t) -
    r(s_{t-1})|`` of the deterministic reference at the collected states, added to the
    actor loss). ``measure`` is the D the multiplier is updated with: ``sampled`` (the collected
    references: the CMDP's expectation) or ``deterministic`` (the deterministic policy's
    reference at the collected states).
    """

    kind: str = "none"
    d_max: float = 0.08
    lambda_0: float = 0.0
    lr: float = 0.05
    lr_up: float | None = None
    lambda_max: float | None = None
    coeff: float = 0.0
    measure: str = "deterministic"
    penalize: str = "policy"
    #: step on the relative error ``(D - d_max) / d_max`` (``LagrangeMultiplier(normalize=)``)
    normalize: bool = False

    def check(self, p: str) -> None:
        _choice(f"{p}.kind", self.kind, CONSTRAINT_KINDS)
        _range(f"{p}.d_max", self.d_max, 0, None, lo_open=True)
        check_dual_ascent(p, self)
        _range(f"{p}.coeff", self.coeff, 0, None)
        _choice(f"{p}.measure", self.measure, ("sampled", "deterministic"))
        _choice(f"{p}.penalize", self.penalize, ("policy", "reward"))


#: Why certified training refuses ``env.noise_std = 0``.
NO_NOISE_CERTIFICATE = (
    "no certificate can hold with env.noise_std=0: without transition noise the Lipschitz "
    "constant L of Theorem 1 is infinite and the bound is vacuous at every gain; set "
    "env.noise_std > 0 (it applies to training and to the closed loop alike)"
)


@dataclass
class SafetyConfig:
    """Certified training (``docs/certify.md``): with ``target_delta`` set, ``train`` trains,
    measures the Theorem-1 terms of the result on the closed loop at ``gains`` with
    ``env.noise_std``, sets ``lagrangian.delta`` to the certified reduced-order ``delta_R`` and
    continues, for at most ``rounds`` rounds.

    ``gains``: the gain pairs to certify at, a mapping gain name -> list of values (their
    product; a gain left out takes ``inner_loop``'s value), or null for ``inner_loop``'s pair,
    e.g. ``safety.gains='{zeta: [0.5, 0.7]}'``.
    """

    target_delta: float | None = None
    rounds: int = 3
    round_iterations: int = 100
    gains: Any = None
    route: str = "analytic"
    lyapunov_margin: float = 0.2

    def check(self, p: str) -> None:
        if self.target_delta is not None:
            _range(f"{p}.target_delta", self.target_delta, 0, 1, lo_open=True, hi_open=True)
        _range(f"{p}.rounds", self.rounds, 1, 1000)
        _range(f"{p}.round_iterations", self.round_iterations, 1, 1_000_000)
        _choice(f"{p}.route", self.route, ("analytic", "fitted"))
        _range(f"{p}.lyapunov_margin", self.lyapunov_margin, 0, 1, lo_open=True)
