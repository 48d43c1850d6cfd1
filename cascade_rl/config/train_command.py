"""The schema of ``python -m cascade_rl.train`` (:class:`TrainConfig`): the training recipe,
tracking, the evaluation set, the constraint and certified training, and the checks across
them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cascade_rl.config.checks import ConfigError, check_range
from cascade_rl.config.checks import fail as _fail
from cascade_rl.config.common import MAX_SEED, EvalConfig, LoggerConfig, check_device
from cascade_rl.config.constraint import NO_NOISE_CERTIFICATE, ConstraintConfig, SafetyConfig
from cascade_rl.config.limits import LimitsConfig
from cascade_rl.config.training import (
    AlgoConfig,
    CurriculumConfig,
    ExplorationConfig,
    LagrangianConfig,
    PolicyConfig,
    ShapingConfig,
)

__all__ = ["TrainConfig"]

_range = check_range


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
    #: what one run may cost (episodes, env-steps), checked before any work
    limits: LimitsConfig = field(default_factory=LimitsConfig)

    def check(self, p: str = "") -> None:
        _range("seed", self.seed, 0, MAX_SEED)
        _range("threads", self.threads, 1, 1024)
        _range("checkpoint_every", self.checkpoint_every, 1, None)
        check_device(self.device)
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
