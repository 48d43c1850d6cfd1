"""The training recipe's schemas: the networks (:class:`PolicyConfig`), PPO-Lagrangian
(:class:`AlgoConfig`), the multiplier (:class:`LagrangianConfig`), the initial-state curriculum,
the task shaping and the exploration schedule."""

from __future__ import annotations

import math
from dataclasses import dataclass

from cascade_rl.config.checks import check_fields, check_range, setting
from cascade_rl.config.checks import fail as _fail
from cascade_rl.config.common import check_dual_ascent

__all__ = ["PolicyConfig", "AlgoConfig", "LagrangianConfig", "CurriculumConfig",
           "ShapingConfig", "ExplorationConfig"]


@dataclass
class PolicyConfig:
    """Actor/critic networks and the policy's own output bounds (each key's help says what)."""

    hidden: list[int] = setting([64, 64], "hidden layer sizes of actor and critics")
    activation: str = setting("tanh", "`tanh`, `relu` or `elu`",
                              choices=("tanh", "relu", "elu"))
    init_log_std: float = setting(-0.5, "initial exploration log-std (pre-tanh)", low=-5, high=2)
    plant_bound: bool = setting(
        True, "with `output_bound` null: the plant's declared policy bound (its task's "
        "`policy_bound`/`policy_low`: the quadrotor's gentle brake `abs(dF) <= 5`, `-0.3 <= "
        "theta* <= 0.1`; the env's bounds for a plant that declares none); false: the env's")
    output_bound: list[float] | None = setting(
        None, "the policy's own bound per entry of the reduced action (`abs(a_i) <= "
        "output_bound[i]`, tanh-squashed, tighter than the env's; one per action entry of the "
        "plant: quadrotor `[dF, theta*]`, motor_cart `[f*]`); null: `plant_bound`")
    output_low: list[float] | None = setting(
        None, "the policy's own bound of the low side per action entry (`-output_low[i] "
        "<= a_i <= output_bound[i]`); null: symmetric (`output_bound`)")

    def check(self, p: str) -> None:
        if not self.hidden or any(not isinstance(h, int) or h < 1 for h in self.hidden):
            _fail(f"{p}.hidden", list(self.hidden), "a non-empty list of ints >= 1")
        check_fields(self, p)
        if self.output_bound is not None:
            if not self.output_bound:
                _fail(f"{p}.output_bound", list(self.output_bound),
                      "null or one bound > 0 per action entry")
            for b in self.output_bound:
                check_range(f"{p}.output_bound", b, 0, None, lo_open=True)
        if self.output_low is not None:
            if self.output_bound is None or not self.output_low:
                _fail(f"{p}.output_low", list(self.output_low),
                      "null, or one bound > 0 per action entry with actor.output_bound set")
            for b in self.output_low:
                check_range(f"{p}.output_low", b, 0, None, lo_open=True)


@dataclass
class AlgoConfig:
    """PPO-Lagrangian (paper: gamma 0.994, lr 4e-4, clip 0.05)."""

    name: str = setting("ppo_lagrangian", "algorithm (`ppo_lagrangian`)")
    loss_mode: str = setting("penalized_reward", "`penalized_reward` (one critic on r - lambda "
                             "c) or `cost_critic` (two critics)",
                             choices=("penalized_reward", "cost_critic"))
    iterations: int = setting(400, "maximum training iterations (one episode per env each)",
                              low=1, high=1_000_000)
    gamma: float = setting(0.994, "discount (paper: 0.994)", low=0, high=1, lo_open=True)
    lmbda: float = setting(0.95, "GAE lambda", low=0, high=1)
    lr: float = setting(8e-4, "actor learning rate (paper: 4e-4, `algo=paper`; twice it trains "
                        "in fewer iterations with the same figures, docs/transfer.md)",
                        low=0, high=1, lo_open=True)
    critic_lr: float = setting(1e-3, "critic learning rate", low=0, high=1, lo_open=True)
    clip_epsilon: float = setting(0.05, "PPO clip range (paper: 0.05)", low=0, high=1,
                                  lo_open=True)
    epochs: int = setting(5, "PPO epochs per iteration", low=1, high=1000)
    minibatch_size: int = setting(1600, "PPO minibatch size (frames)", low=1)
    entropy_coeff: float = setting(0.0, "entropy bonus coefficient (0: no sampled entropy term)",
                                   low=0)
    critic_coeff: float = setting(0.5, "critic loss coefficient", low=0, lo_open=True)
    max_grad_norm: float = setting(0.5, "gradient-norm clip, actor and critics separately",
                                   low=0, lo_open=True)
    # (the bound 1000: a huge scale, e.g. 1e38, overflows float32 to inf)
    reward_scale: float = setting(0.05, "rewards and costs are scaled by this before GAE "
                                  "(value-target normalisation)", low=0, high=1000, lo_open=True)
    normalize_advantage: bool = setting(True, "per-minibatch advantage normalisation")
    early_stop: bool = setting(True, "stop at the first iterate that meets the docs/spec.md §4 "
                               "'trained' criterion")

    def check(self, p: str) -> None:
        check_fields(self, p)


@dataclass
class LagrangianConfig:
    """The multiplier (:class:`~cascade_rl.objectives.LagrangeMultiplier`)."""

    mode: str = setting("dual_ascent", "`dual_ascent` or `pid`", choices=("dual_ascent", "pid"))
    delta: float = setting(0.025, "failure tolerance delta of the constraint (paper: 0.025)",
                           low=0, high=1, lo_open=True, hi_open=True)
    lambda_0: float = setting(1.0, "initial multiplier (paper: 1)")
    lr: float = setting(0.02, "dual-ascent step eta (paper: 0.02)")
    lr_up: float | None = setting(1.5, "step when C > delta (asymmetric ascent; null: "
                                  "symmetric, the paper's)")
    lambda_max: float | None = setting(None, "upper clamp of lambda (null: none)")
    kp: float = setting(0.0, "PID proportional gain", low=0)
    ki: float = setting(0.02, "PID integral gain", low=0)
    kd: float = setting(0.0, "PID derivative gain", low=0)
    ema_alpha_p: float = setting(0.0, "PID: EMA smoothing of the proportional error, [0, 1)",
                                 low=0, high=1, hi_open=True)
    ema_alpha_d: float = setting(0.0, "PID: EMA smoothing of the cost for the derivative, [0, 1)",
                                 low=0, high=1, hi_open=True)

    def check(self, p: str) -> None:
        check_fields(self, p)
        check_dual_ascent(p, self)


@dataclass
class CurriculumConfig:
    """Initial-state curriculum: pull weight ``start_weight`` decaying linearly to 0."""

    enabled: bool = setting(True, "pull initial states toward `anchor` early in training")
    anchor: list[float] | None = setting(
        None, "outer state to pull toward (inside the safe part of the goal ball; one entry per "
        "outer-state entry, checked at start-up); null: the plant's own (its task's `anchor`)")
    start_weight: float = setting(1.0, "initial pull weight in [0, 1]", low=0, high=1)
    decay_iterations: int = setting(60, "iterations over which the weight decays linearly to 0",
                                    low=1)

    def check(self, p: str) -> None:
        if self.anchor is not None and (
            not self.anchor or not all(math.isfinite(a) for a in self.anchor)
        ):
            _fail(f"{p}.anchor", list(self.anchor),
                  "null or finite numbers, one per outer-state entry")
        check_fields(self, p)


@dataclass
class ShapingConfig:
    """Training-only task shaping (``conf/shaping/``; :mod:`cascade_rl.transforms.shaping`)."""

    lookahead: float = setting(
        1.0, "s; the training cost also counts a step whose position this far ahead at the "
        "current velocity crosses the tightened wall (0: off; off for a plant that declares no "
        "wall)", low=0, high=100)
    goal_coeff: float = setting(
        0.5, "training reward -goal_coeff ||p - goal_target|| per step, linear in the distance "
        "(0: off; off for a plant that declares no goal entries)", low=0, high=1000)
    goal_target: list[float] | None = setting(
        None, "the position the goal shaping pulls toward (the plant's goal entries, quadrotor "
        "`[p_x, p_z]`); null: the curriculum anchor's")

    def check(self, p: str) -> None:
        check_fields(self, p)
        if self.goal_target is not None and (
            not self.goal_target or not all(math.isfinite(a) for a in self.goal_target)
        ):
            _fail(f"{p}.goal_target", list(self.goal_target),
                  "null or finite numbers, one per position entry of the plant's goal")


@dataclass
class ExplorationConfig:
    """An exploration schedule (``conf/exploration/``): after each iteration ``k`` the policy's
    log-std (pre-tanh) is capped at a ceiling that stays at ``actor.init_log_std`` until
    iteration ``start``, falls linearly to ``final_log_std`` at iteration ``end`` and stays
    there; the learnt log-std may sit below it. ``final_log_std`` null: no ceiling."""

    final_log_std: float | None = setting(
        None, "the policy's log-std is capped, after each iteration, at a ceiling falling "
        "linearly from actor.init_log_std (at `start`) to this (at `end`); null: no cap",
        low=-5, high=2)
    start: int = setting(0, "iteration at which the log-std ceiling starts to fall", low=0)
    end: int = setting(1, "iteration at which it reaches final_log_std (> start)")

    def check(self, p: str) -> None:
        check_fields(self, p)
        check_range(f"{p}.end", self.end, self.start + 1, None)

    def ceiling(self, k: int, init_log_std: float) -> float | None:
        """The log-std ceiling after iteration ``k`` (None: none).

        Examples:
            >>> e = ExplorationConfig(final_log_std=-1.5, start=10, end=20)
            >>> [e.ceiling(k, -0.5) for k in (0, 10, 15, 20, 99)]
            [-0.5, -0.5, -1.0, -1.5, -1.5]
        """
        if self.final_log_std is None:
            return None
        w = min(1.0, max(0.0, (k - self.start) / (self.end - self.start)))
        return init_log_std + w * (self.final_log_std - init_log_std)
