"""Typed, validated experiment configs (Hydra structured configs registered in the ConfigStore).

Every knob of ``train``, ``transfer`` and ``sweep`` is a field here; ``conf/*.yaml`` only picks
values. :func:`to_settings` turns a composed ``DictConfig`` into these dataclasses and checks
every range, failing at start-up with the key, the value and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

__all__ = [
    "EnvConfig", "PolicyConfig", "AlgoConfig", "LagrangianConfig", "CurriculumConfig",
    "LoggerConfig", "EvalConfig", "InnerLoopConfig", "TrainConfig", "TransferConfig",
    "SweepConfig", "ConfigError", "to_settings", "register_configs",
    "ConstraintConfig", "SafetyConfig", "CertifyConfig",
]


class ConfigError(ValueError):
    """An invalid config value: the message names the key, the value and what is allowed."""


def _fail(key: str, value: Any, allowed: str) -> None:
    raise ConfigError(f"invalid config value {key}={value!r}: allowed {allowed}")


def _range(key, value, lo=None, hi=None, *, lo_open=False, hi_open=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        left = "-inf" if lo is None else f"{lo}"
        right = "inf" if hi is None else f"{hi}"
        _fail(key, value, f"a finite number in {'(' if lo_open or lo is None else '['}{left}, "
                          f"{right}{')' if hi_open or hi is None else ']'}")


def _choice(key, value, choices):
    if value not in choices:
        _fail(key, value, f"one of {list(choices)}")


#: The plants ``env.name`` may select (``cascade_rl.envs.registry`` has their specs).
PLANTS = ("quadrotor", "motor_cart")


@dataclass
class EnvConfig:
    """The plant and task. ``cost_margin`` tightens the safe set during training only.

    ``dF_max``/``theta_max`` are the quadrotor's, ``force_max``/``motor_time_constant`` the motor
    cart's; each plant ignores the other's.
    """

    name: str = "quadrotor"
    num_envs: int = 64
    max_steps: int = 200
    dF_max: float = 5.0
    theta_max: float = 0.5
    noise_std: float = 0.0
    cost_margin: float = 0.0
    force_max: float = 2.0
    motor_time_constant: float = 0.1

    def check(self, p: str) -> None:
        _choice(f"{p}.name", self.name, PLANTS)
        _range(f"{p}.num_envs", self.num_envs, 1, 1_000_000)
        _range(f"{p}.max_steps", self.max_steps, 1, 100_000)
        _range(f"{p}.dF_max", self.dF_max, 0, 9.81, lo_open=True)
        _range(f"{p}.theta_max", self.theta_max, 0, math.pi / 2, lo_open=True)
        _range(f"{p}.noise_std", self.noise_std, 0, 10)
        _range(f"{p}.cost_margin", self.cost_margin, 0, 9)
        _range(f"{p}.force_max", self.force_max, 0, 1000, lo_open=True)
        _range(f"{p}.motor_time_constant", self.motor_time_constant, 0, 100, lo_open=True)


@dataclass
class PolicyConfig:
    """Actor/critic networks; ``theta_bound``/``dF_bound`` are the policy's own output bounds."""

    hidden: list[int] = field(default_factory=lambda: [64, 64])
    activation: str = "tanh"
    init_log_std: float = -0.5
    dF_bound: float = 5.0
    theta_bound: float = 0.1

    def check(self, p: str) -> None:
        if not self.hidden or any(not isinstance(h, int) or h < 1 for h in self.hidden):
            _fail(f"{p}.hidden", list(self.hidden), "a non-empty list of ints >= 1")
        _choice(f"{p}.activation", self.activation, ("tanh", "relu", "elu"))
        _range(f"{p}.init_log_std", self.init_log_std, -5, 2)
        _range(f"{p}.dF_bound", self.dF_bound, 0, None, lo_open=True)
        _range(f"{p}.theta_bound", self.theta_bound, 0, None, lo_open=True)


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
        _range(f"{p}.reward_scale", self.reward_scale, 0, None, lo_open=True)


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
        _range(f"{p}.lambda_0", self.lambda_0, 0, None)
        _range(f"{p}.lr", self.lr, 0, None, lo_open=True)
        if self.lr_up is not None:
            _range(f"{p}.lr_up", self.lr_up, 0, None, lo_open=True)
        if self.lambda_max is not None:
            _range(f"{p}.lambda_max", self.lambda_max, self.lambda_0, None)
        for k in ("kp", "ki", "kd"):
            _range(f"{p}.{k}", getattr(self, k), 0, None)
        for k in ("ema_alpha_p", "ema_alpha_d"):
            _range(f"{p}.{k}", getattr(self, k), 0, 1, hi_open=True)


@dataclass
class CurriculumConfig:
    """Initial-state curriculum: pull weight ``start_weight`` decaying linearly to 0."""

    enabled: bool = True
    #: the outer state to pull toward; ``None``: the plant's own (the quadrotor's
    #: ``[8.925, 0, 9, 0]``, the motor cart's ``[0.8, 0]``). Its length is checked against the
    #: plant's outer state when training starts.
    anchor: list[float] | None = None
    start_weight: float = 1.0
    decay_iterations: int = 60

    def check(self, p: str) -> None:
        if self.anchor is not None and (
            not self.anchor or not all(math.isfinite(a) for a in self.anchor)
        ):
            _fail(f"{p}.anchor", list(self.anchor),
                  "null or finite numbers, one per outer-state entry (quadrotor: 4 "
                  "[p_x, v_x, p_z, v_z], motor_cart: 2 [x, v])")
        _range(f"{p}.start_weight", self.start_weight, 0, 1)
        _range(f"{p}.decay_iterations", self.decay_iterations, 1, None)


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
    """The fixed evaluation set (SPEC §6) and the "trained" criterion (SPEC §4)."""

    num_initial_states: int = 100
    seed: int = 2024
    every: int = 5
    goal_distance: float = 0.25

    def check(self, p: str) -> None:
        _range(f"{p}.num_initial_states", self.num_initial_states, 1, 1_000_000)
        _range(f"{p}.every", self.every, 1, None)
        _range(f"{p}.goal_distance", self.goal_distance, 0, None, lo_open=True)


@dataclass
class InnerLoopConfig:
    """PD inner loop and reference-rate filter (SPEC §3); ``k_p``, ``k_i`` and ``command_max``
    are the motor cart's PI force loop (``docs/motor_cart.md``)."""

    omega_n: float = 6.0
    zeta: float = 0.7
    time_constant: float = 0.1
    reset_mode: str = "hold"
    #: pitch-moment limit of the full plant in N·m (the closed-loop env's ``moment_max``); up to
    #: 1e38 (float32) to let an unstable loop run to non-finite values instead of saturating.
    moment_max: float = 10.0
    #: motor cart: PI proportional gain (dimensionless) and integral gain (1/s)
    k_p: float = 1.0
    k_i: float = 8.0
    #: motor cart: motor-command limit of the full plant in N (up to 1e38, as ``moment_max``)
    command_max: float = 10.0

    def check(self, p: str) -> None:
        _range(f"{p}.omega_n", self.omega_n, 0, 1000, lo_open=True)
        _range(f"{p}.zeta", self.zeta, 0, 100)
        _range(f"{p}.time_constant", self.time_constant, 0, None, lo_open=True)
        _choice(f"{p}.reset_mode", self.reset_mode, ("hold", "zero"))
        _range(f"{p}.moment_max", self.moment_max, 0, 1e38, lo_open=True)
        _range(f"{p}.k_p", self.k_p, 0, 1000)
        _range(f"{p}.k_i", self.k_i, 0, 10000)
        _range(f"{p}.command_max", self.command_max, 0, 1e38, lo_open=True)


#: ``constraint.kind``: no reference-variation control, a Lagrangian constraint, a fixed penalty.
CONSTRAINT_KINDS = ("none", "lagrangian", "penalty")


@dataclass
class ConstraintConfig:
    """Reference-variation control in training (``docs/certify.md``): the pitch reference's
    ``D = E sum_{t>=1} |theta*_t - theta*_{t-1}|`` (rad per episode) of Theorem 1.

    ``kind="lagrangian"``: a second constraint ``D <= d_max`` with its own multiplier
    ``lambda_2`` (dual ascent with ``lambda_0``/``lr``/``lr_up``/``lambda_max``);
    ``kind="penalty"``: a fixed coefficient ``coeff`` instead. ``penalize`` is where the term
    acts: ``reward`` (penalised reward ``r - lambda_1 c - lambda_2 |theta*_t - theta*_{t-1}|``
    on the collected, sampled references) or ``policy`` (``lambda_2 T mean_t |theta*(s_t) -
    theta*(s_{t-1})|`` of the deterministic reference at the collected states, added to the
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

    def check(self, p: str) -> None:
        _choice(f"{p}.kind", self.kind, CONSTRAINT_KINDS)
        _range(f"{p}.d_max", self.d_max, 0, None, lo_open=True)
        _range(f"{p}.lambda_0", self.lambda_0, 0, None)
        _range(f"{p}.lr", self.lr, 0, None, lo_open=True)
        if self.lr_up is not None:
            _range(f"{p}.lr_up", self.lr_up, 0, None, lo_open=True)
        if self.lambda_max is not None:
            _range(f"{p}.lambda_max", self.lambda_max, self.lambda_0, None)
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
    measures the Theorem-1 terms of the result on the closed loop at the gains (``omega_n`` x
    ``zeta``; null: ``inner_loop``'s pair) with ``env.noise_std``, sets ``lagrangian.delta`` to
    the certified reduced-order ``delta_R`` and continues, for at most ``rounds`` rounds."""

    target_delta: float | None = None
    rounds: int = 3
    round_iterations: int = 100
    omega_n: list[float] | None = None
    zeta: list[float] | None = None
    route: str = "analytic"
    lyapunov_margin: float = 0.2

    def check(self, p: str) -> None:
        if self.target_delta is not None:
            _range(f"{p}.target_delta", self.target_delta, 0, 1, lo_open=True, hi_open=True)
        _range(f"{p}.rounds", self.rounds, 1, 1000)
        _range(f"{p}.round_iterations", self.round_iterations, 1, 1_000_000)
        for key, hi in (("omega_n", 1000), ("zeta", 100)):
            values = getattr(self, key)
            if values is not None:
                if not values:
                    _fail(f"{p}.{key}", values, "null or a non-empty list")
                for v in values:
                    _range(f"{p}.{key}", v, 0, hi, lo_open=key == "omega_n")
        _choice(f"{p}.route", self.route, ("analytic", "fitted"))
        _range(f"{p}.lyapunov_margin", self.lyapunov_margin, 0, 1, lo_open=True)


@dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    actor: PolicyConfig = field(default_factory=PolicyConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    lagrangian: LagrangianConfig = field(default_factory=LagrangianConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    seed: int = 0
    device: str = "cpu"
    threads: int = 1
    checkpoint_every: int = 10
    resume: bool = False
    checkpoint: str | None = None
    output: str = "policy.pt"
    progress: bool = True
    #: reference-variation control (``conf/constraint/``) and certified training (``safety``);
    #: ``inner_loop`` is used only by certified training (the closed loop it certifies).
    constraint: ConstraintConfig = field(default_factory=ConstraintConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    inner_loop: InnerLoopConfig = field(default_factory=InnerLoopConfig)

    def check(self, p: str = "") -> None:
        _range("threads", self.threads, 1, 1024)
        _range("checkpoint_every", self.checkpoint_every, 1, None)
        _choice("device", self.device.split(":")[0], ("cpu", "cuda", "mps"))
        if self.constraint.kind == "lagrangian" and self.algo.loss_mode != "penalized_reward":
            _fail("constraint.kind", self.constraint.kind,
                  "'none' or 'penalty' with algo.loss_mode=cost_critic (a second constraint "
                  "needs algo.loss_mode=penalized_reward)")
        if self.safety.target_delta is not None and not self.env.noise_std > 0:
            raise ConfigError(f"invalid config value safety.target_delta="
                              f"{self.safety.target_delta!r}: {NO_NOISE_CERTIFICATE}")


@dataclass
class TransferConfig:
    policy: str = "results/policy.pt"
    env: EnvConfig = field(default_factory=EnvConfig)
    inner_loop: InnerLoopConfig = field(default_factory=InnerLoopConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=lambda: LoggerConfig(backend="none"))
    delta: float = 0.025
    #: ``margin`` of the analytic (Lyapunov) certificate, see ``safety.analytic_alpha_beta``.
    lyapunov_margin: float = 0.2
    output: str = "transfer.json"
    device: str = "cpu"
    threads: int = 1

    def check(self, p: str = "") -> None:
        _range("delta", self.delta, 0, 1, lo_open=True, hi_open=True)
        _range("lyapunov_margin", self.lyapunov_margin, 0, 1, lo_open=True)
        _range("threads", self.threads, 1, 1024)


@dataclass
class SweepConfig:
    policy: str = "results/policy.pt"
    env: EnvConfig = field(default_factory=EnvConfig)
    inner_loop: InnerLoopConfig = field(default_factory=InnerLoopConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=lambda: LoggerConfig(backend="none"))
    omega_n: list[float] = field(default_factory=lambda: [float(w) for w in range(2, 13)])
    zeta: list[float] = field(default_factory=lambda: [round(0.1 * z, 1) for z in range(2, 11)])
    #: the motor cart's grid (``env=motor_cart``; the quadrotor's is ``omega_n`` × ``zeta``)
    k_p: list[float] = field(default_factory=lambda: [0.5 * k for k in range(9)])
    k_i: list[float] = field(default_factory=lambda: [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0])
    delta: float = 0.025
    #: ``margin`` of the analytic (Lyapunov) certificate, see ``safety.analytic_alpha_beta``.
    lyapunov_margin: float = 0.2
    output: str = "sweep.json"
    #: also write the report (table + heatmaps) next to ``output`` and log it with ``logger``.
    report: bool = False
    device: str = "cpu"
    threads: int = 1

    def check(self, p: str = "") -> None:
        _range("delta", self.delta, 0, 1, lo_open=True, hi_open=True)
        _range("lyapunov_margin", self.lyapunov_margin, 0, 1, lo_open=True)
        _range("threads", self.threads, 1, 1024)
        # InnerLoopConfig's ranges
        for key, hi in (("omega_n", 1000), ("zeta", 100), ("k_p", 1000), ("k_i", 10000)):
            values = getattr(self, key)
            if not values:
                _fail(key, values, "a non-empty list")
            for v in values:
                _range(key, v, 0, hi, lo_open=key == "omega_n")
            if len(set(values)) != len(values):
                _fail(key, list(values), "distinct values")


def to_settings(cfg: DictConfig, schema: type):
    """Composed Hydra config -> validated dataclass instance of ``schema``.

    Raises:
        ConfigError: naming the key, the value and the allowed range.
    """
    merged = OmegaConf.merge(OmegaConf.structured(schema), cfg)
    obj = OmegaConf.to_object(merged)
    for f in fields(obj):
        value = getattr(obj, f.name)
        if is_dataclass(value):
            value.check(f.name)
    obj.check()
    return obj


def register_configs() -> None:
    """Registers the schemas so ``conf/*.yaml`` are type-checked against them."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="transfer_schema", node=TransferConfig)
    cs.store(name="sweep_schema", node=SweepConfig)
    cs.store(name="certify_schema", node=CertifyConfig)


@dataclass
class CertifyConfig:
    """``python -m cascade_rl.certify``: the Theorem-1 terms of a policy at one gain pair (or a
    grid ``omega_n`` x ``zeta``), its bound, and the reduced-order ``delta_R`` that certifies
    ``target_delta`` (``docs/certify.md``)."""

    policy: str = "results/policy.pt"
    env: EnvConfig = field(default_factory=EnvConfig)
    inner_loop: InnerLoopConfig = field(default_factory=InnerLoopConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=lambda: LoggerConfig(backend="none"))
    #: the grid; null: the pair ``inner_loop.omega_n``, ``inner_loop.zeta``
    omega_n: list[float] | None = None
    zeta: list[float] | None = None
    target_delta: float = 0.05
    delta: float = 0.025
    lyapunov_margin: float = 0.2
    output: str = "certify.json"
    table: str = "certify.csv"
    device: str = "cpu"
    threads: int = 1

    def check(self, p: str = "") -> None:
        _range("target_delta", self.target_delta, 0, 1, lo_open=True, hi_open=True)
        _range("delta", self.delta, 0, 1, lo_open=True, hi_open=True)
        _range("lyapunov_margin", self.lyapunov_margin, 0, 1, lo_open=True)
        _range("threads", self.threads, 1, 1024)
        for key, hi in (("omega_n", 1000), ("zeta", 100)):
            values = getattr(self, key)
            if values is None:
                continue
            if not values:
                _fail(key, values, "null or a non-empty list")
            for v in values:
                _range(key, v, 0, hi, lo_open=key == "omega_n")
            if len(set(values)) != len(values):
                _fail(key, list(values), "distinct values")
