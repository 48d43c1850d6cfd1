"""The training recipe's schemas: the networks (:class:`PolicyConfig`), PPO-Lagrangian
(:class:`AlgoConfig`), the multiplier (:class:`LagrangianConfig`), the initial-state curriculum,
the task shaping and the exploration schedule."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from cascade_rl.config.checks import check_choice, check_range
from cascade_rl.config.checks import fail as _fail
from cascade_rl.config.common import check_dual_ascent

__all__ = ["PolicyConfig", "AlgoConfig", "LagrangianConfig", "CurriculumConfig",
           "ShapingConfig", "ExplorationConfig"]

_range, _choice = check_range, check_choice


@dataclass
class PolicyConfig:
    """Actor/critic networks. ``output_bound``: the policy's own bound per entry of the reduced
    action (``|a_i| <= output_bound[i]``, tanh-squashed; tighter than the env's, which still
    clips), or null for the env's bounds. ``output_low``: the bound of the low side instead
    (``-output_low[i] <= a_i <= output_bound[i]``; null: symmetric), e.g. more pitch to brake
    away from the wall than to approach it."""

    hidden: list[int] = field(default_factory=lambda: [64, 64])
    activation: str = "tanh"
    init_log_std: float = -0.5
    output_bound: list[float] | None = None
    output_low: list[float] | None = None

    def check(self, p: str) -> None:
        if not self.hidden or any(not isinstance(h, int) or h < 1 for h in self.hidden):
            _fail(f"{p}.hidden", list(self.hidden), "a non-empty list of ints >= 1")
        _choice(f"{p}.activation", self.activation, ("tanh", "relu", "elu"))
        _range(f"{p}.init_log_std", self.init_log_std, -5, 2)
        if self.output_bound is not None:
            if not self.output_bound:
                _fail(f"{p}.output_bound", list(self.output_bound),
                      "null or one bound > 0 per action entry")
            for b in self.output_bound:
                _range(f"{p}.output_bound", b, 0, None, lo_open=True)
        if self.output_low is not None:
            if self.output_bound is None or not self.output_low:
                _fail(f"{p}.output_low", list(self.output_low),
                      "null, or one bound > 0 per action entry with actor.output_bound set")
            for b in self.output_low:
                _range(f"{p}.output_low", b, 0, None, lo_open=True)


@dataclass
class AlgoConfig:
    """PPO-Lagrangian (paper: gamma 0.994, lr 4e-4, clip 0.05)."""

    name: str = "ppo_lagrangian"
    loss_mode: str = "penalized_reward"
    iterations: int = 400
    gamma: float = 0.994
    lmbda: float = 0.95
    lr: float = 4e-4
    critic_lr: float = 1e-3
    clip_epsilon: float = 0.05
    epochs: int = 5
    minibatch_size: int = 1600
    entropy_coeff: float = 0.0
    critic_coeff: float = 0.5
    max_grad_norm: float = 0.5
    reward_scale: float = 0.05
    normalize_advantage: bool = True
    early_stop: bool = True

    def check(self, p: str) -> None:
        _choice(f"{p}.loss_mode", self.loss_mode, ("penalized_reward", "cost_critic"))
        _range(f"{p}.iterations", self.iterations, 1, 1_000_000)
        _range(f"{p}.gamma", self.gamma, 0, 1, lo_open=True)
        _range(f"{p}.lmbda", self.lmbda, 0, 1)
        _range(f"{p}.lr", self.lr, 0, 1, lo_open=True)
        _range(f"{p}.critic_lr", self.critic_lr, 0, 1, lo_open=True)
        _range(f"{p}.clip_epsilon", self.clip_epsilon, 0, 1, lo_open=True)
        _range(f"{p}.epochs", self.epochs, 1, 1000)
        _range(f"{p}.minibatch_size", self.minibatch_size, 1, None)
        _range(f"{p}.entropy_coeff", self.entropy_coeff, 0, None)
        _range(f"{p}.critic_coeff", self.critic_coeff, 0, None, lo_open=True)
        _range(f"{p}.max_grad_norm", self.max_grad_norm, 0, None, lo_open=True)
        _range(f"{p}.reward_scale", self.reward_scale, 0, 1000, lo_open=True)  # 1e38: inf


@dataclass
class LagrangianConfig:
    """The multiplier (:class:`~cascade_rl.objectives.LagrangeMultiplier`)."""

    mode: str = "dual_ascent"
    delta: float = 0.025
    lambda_0: float = 1.0
    lr: float = 0.02
    lr_up: float | None = None
    lambda_max: float | None = None
    kp: float = 0.0
    ki: float = 0.02
    kd: float = 0.0
    ema_alpha_p: float = 0.0
    ema_alpha_d: float = 0.0

    def check(self, p: str) -> None:
        _choice(f"{p}.mode", self.mode, ("dual_ascent", "pid"))
        _range(f"{p}.delta", self.delta, 0, 1, lo_open=True, hi_open=True)
        check_dual_ascent(p, self)
        for k in ("kp", "ki", "kd"):
            _range(f"{p}.{k}", getattr(self, k), 0, None)
        for k in ("ema_alpha_p", "ema_alpha_d"):
            _range(f"{p}.{k}", getattr(self, k), 0, 1, hi_open=True)


@dataclass
class CurriculumConfig:
    """Initial-state curriculum: pull weight ``start_weight`` decaying linearly to 0."""

    enabled: bool = True
    #: the outer state to pull toward; ``None``: the plant's own ``curriculum_anchor``. Its
    #: length is checked against the plant's outer state at start-up.
    anchor: list[float] | None = None
    start_weight: float = 1.0
    decay_iterations: int = 60

    def check(self, p: str) -> None:
        if self.anchor is not None and (
            not self.anchor or not all(math.isfinite(a) for a in self.anchor)
        ):
            _fail(f"{p}.anchor", list(self.anchor),
                  "null or finite numbers, one per outer-state entry")
        _range(f"{p}.start_weight", self.start_weight, 0, 1)
        _range(f"{p}.decay_iterations", self.decay_iterations, 1, None)


@dataclass
class ShapingConfig:
    """Training-only task shaping (``conf/shaping/``; :mod:`cascade_rl.transforms.shaping`).

    ``lookahead`` (s): the training cost also counts a step whose position ``lookahead``
    seconds ahead at the current velocity crosses the tightened wall ``x_max - env.cost_margin``
    (0: off). ``goal_coeff``: a reward of ``-goal_coeff·||p - goal_target||`` per step (0:
    off); ``goal_target`` the position (the plant's goal entries), ``None``: the position of
    the plant's curriculum anchor.
    """

    lookahead: float = 0.0
    goal_coeff: float = 0.0
    goal_target: list[float] | None = None

    def check(self, p: str) -> None:
        _range(f"{p}.lookahead", self.lookahead, 0, 100)
        _range(f"{p}.goal_coeff", self.goal_coeff, 0, 1000)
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

    final_log_std: float | None = None
    start: int = 0
    end: int = 1

    def check(self, p: str) -> None:
        if self.final_log_std is not None:
            _range(f"{p}.final_log_std", self.final_log_std, -5, 2)
        _range(f"{p}.start", self.start, 0, None)
        _range(f"{p}.end", self.end, self.start + 1, None)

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
