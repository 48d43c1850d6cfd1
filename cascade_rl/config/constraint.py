"""Reference-variation control (:class:`ConstraintConfig`) and certified training
(:class:`SafetyConfig`) of ``train`` (``docs/certify.md``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cascade_rl.config.checks import check_fields, setting
from cascade_rl.config.common import check_dual_ascent

__all__ = ["CONSTRAINT_KINDS", "ConstraintConfig", "NO_NOISE_CERTIFICATE", "SafetyConfig"]

#: ``constraint.kind``: no reference-variation control, a Lagrangian constraint, a fixed penalty.
CONSTRAINT_KINDS = ("none", "lagrangian", "penalty")


@dataclass
class ConstraintConfig:
    """Reference-variation control in training (``docs/certify.md``): the inner reference's
    ``D = E sum_{t>=1} |r_t - r_{t-1}|`` (the reference's unit per episode; the quadrotor's
    ``r = theta*`` in rad) of Theorem 1.

    ``penalize=policy`` adds ``lambda_2 T mean_t |r(s_t) - r(s_{t-1})|`` of the deterministic
    reference at the collected states to the actor loss; ``penalize=reward`` penalises the
    reward with ``lambda_2 |r_t - r_{t-1}|`` of the collected, sampled references.
    """

    kind: str = setting("none", "reference-variation control: `none`, `lagrangian` (a second "
                        "constraint D <= d_max, own multiplier) or `penalty` (fixed coeff)",
                        choices=CONSTRAINT_KINDS)
    d_max: float = setting(0.08, "bound D_max on E sum_t |r_t - r_{t-1}| of the inner reference "
                           "r (quadrotor: theta*, rad), per episode (`lagrangian`)",
                           low=0, lo_open=True)
    lambda_0: float = setting(0.0, "initial multiplier lambda_2 of the D constraint")
    lr: float = setting(0.05, "dual-ascent step of lambda_2 (per unit of D - d_max)")
    lr_up: float | None = setting(None, "step of lambda_2 when D > d_max (null: lr)")
    lambda_max: float | None = setting(None, "upper clamp of lambda_2 (null: none)")
    coeff: float = setting(0.0, "fixed coefficient of the reference-variation term (`penalty`)",
                           low=0)
    measure: str = setting("deterministic", "D the multiplier sees: `deterministic` (the "
                           "deterministic reference at the collected states) or `sampled` (the "
                           "collected actions)", choices=("sampled", "deterministic"))
    penalize: str = setting("policy", "where the term acts: `policy` (actor loss, deterministic "
                            "reference, differentiable) or `reward` (r - lambda_2 |dr| of the "
                            "sampled actions)", choices=("policy", "reward"))
    normalize: bool = setting(False, "step lambda_2 on the relative error (D - d_max) / d_max "
                              "instead of D - d_max (`LagrangeMultiplier(normalize=)`)")

    def check(self, p: str) -> None:
        check_fields(self, p)
        check_dual_ascent(p, self)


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
    continues, for at most ``rounds`` rounds."""

    target_delta: float | None = setting(
        None, "target full-order failure probability; set: train, certify, tighten "
        "lagrangian.delta, repeat (null: plain training; needs env.noise_std > 0)",
        low=0, high=1, lo_open=True, hi_open=True)
    rounds: int = setting(3, "maximum rounds of certified training", low=1, high=1000)
    round_iterations: int = setting(100, "iterations budget of each round after the first (the "
                                    "first: algo.iterations)", low=1, high=1_000_000)
    gains: Any = setting(None, "gain pairs the certificate must hold at: a mapping gain name -> "
                         "list of values, their product; a gain left out takes inner_loop's "
                         "value (null: inner_loop's pair), e.g. `safety.gains='{zeta: [0.5, "
                         "0.7]}'`")
    route: str = setting("analytic", "bound terms to invert: `analytic` (Lyapunov certificate) "
                         "or `fitted` (empirical fit)", choices=("analytic", "fitted"))
    lyapunov_margin: float = setting(0.2, "margin of the analytic Lyapunov certificate in "
                                     "certified training", low=0, high=1, lo_open=True)

    def check(self, p: str) -> None:
        check_fields(self, p)
