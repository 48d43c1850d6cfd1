"""The schema of ``python -m cascade_rl.train`` (:class:`TrainConfig`): the training recipe,
tracking, the evaluation set, the constraint and certified training, and the checks across
them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cascade_rl.config.checks import ConfigError, check_fields, setting
from cascade_rl.config.checks import fail as _fail
from cascade_rl.config.common import (
    COMPILE_HELP,
    MAX_SEED,
    EvalConfig,
    LoggerConfig,
    check_device,
)
from cascade_rl.config.constraint import NO_NOISE_CERTIFICATE, ConstraintConfig, SafetyConfig
from cascade_rl.config.limits import LimitsConfig
from cascade_rl.config.mismatch import MismatchConfig
from cascade_rl.config.training import (
    AlgoConfig,
    CurriculumConfig,
    ExplorationConfig,
    LagrangianConfig,
    PolicyConfig,
    ShapingConfig,
)

__all__ = ["TrainConfig"]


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
    eval: EvalConfig = field(default_factory=lambda: EvalConfig(min_in_goal=0.9))
    seed: int = setting(0, "seed of every random draw (iteration k uses (seed, k))",
                        low=0, high=MAX_SEED)
    device: str = setting("cpu", "`cpu`, `cuda`, `cuda:N` or `mps`")
    threads: int = setting(1, "torch threads (1 is fastest for these small networks on 2 cores)",
                           low=1, high=1024)
    compile: bool = setting(False, COMPILE_HELP)
    checkpoint_every: int = setting(10, "write `checkpoint.pt` every this many iterations (and "
                                    "at the end)", low=1)
    resume: bool = setting(False, "continue from `checkpoint.pt` in the run dir")
    resume_allow_changes: bool = setting(
        False, "let `resume=true` continue a checkpoint made with another config (seed, env, "
        "...); otherwise that is refused, naming the changed keys")
    checkpoint: str | None = setting(None, "continue from this checkpoint file instead")
    output: str = setting("policy.pt", "the policy file written in the run dir")
    progress: bool = setting(True, "show the progress bar")
    #: reference-variation control (``conf/constraint/``) and certified training (``safety``)
    constraint: ConstraintConfig = field(default_factory=ConstraintConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    inner_loop: Any = None
    grid: Any = None
    #: what one run may cost (episodes, env-steps), checked before any work
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    domain_randomisation: MismatchConfig = setting(
        MismatchConfig(), "domain randomisation: the reduced model's parameters drawn per "
        "episode at reset from this distribution (the language of `mismatch=`, "
        "`conf/mismatch/`; its params only: the reduced model has no inner loop to lag, delay "
        "or measure; docs/mismatch.md)")

    def check(self, p: str = "") -> None:
        check_fields(self, "")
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
