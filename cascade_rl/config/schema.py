"""Typed experiment configs: the schemas of ``train``, ``transfer``, ``sweep`` and ``certify``.

Every knob is a field here or in a plant's own schema (``env``, ``inner_loop``: the plant's
:class:`~cascade_rl.plants.EnvConfig` / :class:`~cascade_rl.plants.InnerLoopConfig` subclasses,
typed when the plant is known, see :func:`cascade_rl.config.settings.to_settings`);
``conf/*.yaml`` only picks values. Each ``check`` fails with the key, the value and what is
allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from cascade_rl.config.checks import ConfigError, check_choice, check_range
from cascade_rl.config.checks import fail as _fail
from cascade_rl.config.memory import check_grid_memory

__all__ = [
    "PolicyConfig", "AlgoConfig", "LagrangianConfig", "CurriculumConfig", "ShapingConfig",
    "ExplorationConfig", "LoggerConfig",
    "EvalConfig", "TrainConfig", "TransferConfig", "SweepConfig", "ConstraintConfig",
    "SafetyConfig", "CertifyConfig", "EvaluationCommandConfig", "ConfidenceConfig",
    "CONSTRAINT_KINDS",
    "NO_NOISE_CERTIFICATE",
]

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


def _check_dual_ascent(p: str, cfg) -> None:
    """The dual-ascent steps of a multiplier: ``lambda_0``, ``lr``, ``lr_up``, ``lambda_max``."""
    _range(f"{p}.lambda_0", cfg.lambda_0, 0, None)
    _range(f"{p}.lr", cfg.lr, 0, None, lo_open=True)
    if cfg.lr_up is not None:
        _range(f"{p}.lr_up", cfg.lr_up, 0, None, lo_open=True)
    if cfg.lambda_max is not None:
        _range(f"{p}.lambda_max", cfg.lambda_max, cfg.lambda_0, None)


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
        _check_dual_ascent(p, self)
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


@dataclass
class LoggerConfig:
    """Experiment tracking. wandb runs offline unless ``mode=online`` (or ``WANDB_MODE``)."""

    backend: str = "wandb"
    project: str = "cascade_rl"
    mode: str = "offline"
    group: str | None = None

    def check(self, p: str) -> None:
        _choice(f"{p}.backend", self.backend, ("wandb", "csv", "tensorboard", "none"))
        _choice(f"{p}.mode", self.mode, ("offline", "online", "disabled"))


@dataclass
class EvalConfig:
    """The fixed evaluation set (docs/spec.md §6) and the "trained" criterion (docs/spec.md §4)."""

    num_initial_states: int = 100
    seed: int = 2024
    every: int = 5
    goal_distance: float = 0.25
    #: "trained" also needs this fraction of the evaluation episodes to end strictly within
    #: ``goal_radius`` of the goal (0: no such requirement)
    min_in_goal: float = 0.0
    goal_radius: float = 0.1

    def check(self, p: str) -> None:
        _range(f"{p}.num_initial_states", self.num_initial_states, 1, 1_000_000)
        _range(f"{p}.seed", self.seed, 0, MAX_SEED)
        _range(f"{p}.every", self.every, 1, None)
        _range(f"{p}.goal_distance", self.goal_distance, 0, None, lo_open=True)
        _range(f"{p}.min_in_goal", self.min_in_goal, 0, 1)
        _range(f"{p}.goal_radius", self.goal_radius, 0, None, lo_open=True)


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
        _check_dual_ascent(p, self)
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


#: Largest ``seed`` / ``eval.seed`` (torch's generators take a 64-bit seed; the envs' need >= 0).
MAX_SEED = 2**63 - 1


def _check_device(device: str) -> None:
    """``cpu``, ``cuda``, ``cuda:<i>`` or ``mps``, and available on this machine."""
    kind, sep, index = str(device).partition(":")
    _choice("device", kind, ("cpu", "cuda", "mps"))
    if kind == "cpu" and not sep:
        return
    import torch

    if kind == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if not count:
            why = "a CPU-only build of torch" if torch.version.cuda is None else "no GPU found"
            _fail("device", device, f"'cpu' (CUDA is not available on this machine: {why})")
        if sep and not (index.isdigit() and int(index) < count):
            _fail("device", device, f"'cuda' or 'cuda:<i>' with i in [0, {count - 1}]")
    elif kind == "mps":
        mps = getattr(torch.backends, "mps", None)
        if mps is None or not mps.is_available():
            _fail("device", device, "'cpu' (MPS is not available on this machine)")
        if sep:
            _fail("device", device, "'mps'")
    else:
        _fail("device", device, "'cpu'")


@dataclass
class TrainConfig:
    """``python -m cascade_rl.train``. ``env``/``inner_loop``/``grid`` are the plant's
    (``conf/env/<plant>.yaml``); ``inner_loop`` is used only by certified training."""

    env: Any = None
    actor: PolicyConfig = field(default_factory=PolicyConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    lagrangian: LagrangianConfig = field(default_factory=LagrangianConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    shaping: ShapingConfig = field(default_factory=ShapingConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    seed: int = 0
    device: str = "cpu"
    threads: int = 1
    #: compile the env step with ``torch.compile(fullgraph=True)`` (training's collection);
    #: results equal to eager within float32 rounding, not bit for bit (docs/performance.md)
    compile: bool = False
    checkpoint_every: int = 10
    resume: bool = False
    #: let ``resume=true`` continue a checkpoint made with another config (seed, env, ...)
    resume_allow_changes: bool = False
    checkpoint: str | None = None
    output: str = "policy.pt"
    progress: bool = True
    #: reference-variation control (``conf/constraint/``) and certified training (``safety``)
    constraint: ConstraintConfig = field(default_factory=ConstraintConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    inner_loop: Any = None
    grid: Any = None

    def check(self, p: str = "") -> None:
        _range("seed", self.seed, 0, MAX_SEED)
        _range("threads", self.threads, 1, 1024)
        _range("checkpoint_every", self.checkpoint_every, 1, None)
        _check_device(self.device)
        fin = self.exploration.final_log_std
        if fin is not None and fin > self.actor.init_log_std:
            _fail("exploration.final_log_std", fin,
                  f"null or a number <= actor.init_log_std={self.actor.init_log_std} (the "
                  "schedule only lowers the exploration noise)")
        if self.constraint.kind == "lagrangian" and self.algo.loss_mode != "penalized_reward":
            _fail("constraint.kind", self.constraint.kind,
                  "'none' or 'penalty' with algo.loss_mode=cost_critic (a second constraint "
                  "needs algo.loss_mode=penalized_reward)")
        if self.safety.target_delta is not None and not self.env.noise_std > 0:
            raise ConfigError(f"invalid config value safety.target_delta="
                              f"{self.safety.target_delta!r}: {NO_NOISE_CERTIFICATE}")


@dataclass
class ConfidenceConfig:
    """The Monte-Carlo certificate of the gain pairs (``docs/certify.md``, ``docs/spec.md`` §8).

    An exact (Clopper–Pearson) one-sided upper bound on each pair's failure probability from
    its episodes; a pair is certified when the bound is at most ``target_failure``.
    ``region``: ``joint`` makes the certified set hold simultaneously over the ``m`` pairs at
    ``level`` (Bonferroni: each pair at ``1 - (1 - level) / m``; with 0 failures that needs
    ``N >= ln(m / (1 - level)) / target_failure``, 756 for the paper's 99 pairs), ``per_pair``
    each pair on its own at ``level`` (``N >= 299``). ``design``: ``fixed`` certifies from the
    sweep's ``eval.num_initial_states`` episodes; ``adaptive`` samples the pairs in ``rounds``
    rounds of fresh initial conditions (the first with ``first_round`` episodes per pair),
    stops a pair once certified or refuted, and spends ``final_share`` of each pair's error at
    the last look and the rest evenly over the earlier ones
    (:func:`~cascade_rl.safety.sequential.plan_rounds`)."""

    level: float = 0.95
    target_failure: float = 0.01
    region: str = "joint"
    design: str = "fixed"
    rounds: int = 6
    first_round: int = 100
    final_share: float = 0.9

    def check(self, p: str) -> None:
        _range(f"{p}.level", self.level, 0, 1, lo_open=True, hi_open=True)
        _range(f"{p}.target_failure", self.target_failure, 0, 1, lo_open=True, hi_open=True)
        _choice(f"{p}.region", self.region, ("joint", "per_pair"))
        _choice(f"{p}.design", self.design, ("fixed", "adaptive"))
        _int_range(f"{p}.rounds", self.rounds, 1, 100)
        _int_range(f"{p}.first_round", self.first_round, 1, 10**7)
        _range(f"{p}.final_share", self.final_share, 0, 1, lo_open=True)
        if self.rounds > 1 and self.final_share == 1:
            _fail(f"{p}.final_share", self.final_share,
                  f"< 1 with {p}.rounds={self.rounds} (the earlier looks need some error)")


def _int_range(key: str, value, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        _fail(key, value, f"an integer in [{lo}, {hi}]")
    _range(key, value, lo, hi)


@dataclass
class EvaluationCommandConfig:
    """What ``transfer``, ``sweep`` and ``certify`` share: the policy file, the plant's nodes
    (``env``, ``inner_loop``, ``grid``), the evaluation set, tracking, the theorem's ``delta``
    and Lyapunov ``margin`` (see ``safety.lyapunov_certificate``), the output and the device."""

    policy: str = "results/policy.pt"
    env: Any = None
    inner_loop: Any = None
    grid: Any = None
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=lambda: LoggerConfig(backend="none"))
    delta: float = 0.025
    lyapunov_margin: float = 0.2
    confidence: ConfidenceConfig = field(default_factory=ConfidenceConfig)
    output: str = "result.json"
    device: str = "cpu"
    threads: int = 1
    #: compile the env step with ``torch.compile(fullgraph=True)`` (every rollout); results
    #: equal to eager within float32 rounding, not bit for bit (docs/performance.md)
    compile: bool = False

    def check(self, p: str = "") -> None:
        _range("delta", self.delta, 0, 1, lo_open=True, hi_open=True)
        _range("lyapunov_margin", self.lyapunov_margin, 0, 1, lo_open=True)
        _range("threads", self.threads, 1, 1024)
        _check_device(self.device)
        try:  # refused before any work, not after the initial states and the reduced rollout
            check_grid_memory(self.eval.num_initial_states, self.env.max_steps)
        except ValueError as err:
            raise ConfigError(f"invalid config value eval.num_initial_states="
                              f"{self.eval.num_initial_states}: {err}") from None


@dataclass
class TransferConfig(EvaluationCommandConfig):
    """``python -m cascade_rl.transfer``: one gain pair (``inner_loop``'s) on the closed loop."""

    output: str = "transfer.json"


@dataclass
class SweepConfig(EvaluationCommandConfig):
    """``python -m cascade_rl.sweep``: the gain grid ``grid`` (gain name -> values, the plant's
    default from ``conf/env/<plant>.yaml``, e.g. ``grid.omega_n=[2,3,4]``) as one batch."""

    output: str = "sweep.json"
    #: also write the report (table + heatmaps) next to ``output`` and log it with ``logger``.
    report: bool = False


@dataclass
class CertifyConfig(EvaluationCommandConfig):
    """``python -m cascade_rl.certify``: the Theorem-1 terms of a policy at one gain pair (or
    the grid ``gains``: gain name -> values, their product; null: ``inner_loop``'s pair), its
    bound, and the reduced-order ``delta_R`` that certifies ``target_delta``
    (``docs/certify.md``)."""

    gains: Any = None
    target_delta: float = 0.05
    output: str = "certify.json"
    table: str = "certify.csv"

    def check(self, p: str = "") -> None:
        _range("target_delta", self.target_delta, 0, 1, lo_open=True, hi_open=True)
        super().check(p)
