"""Typed experiment configs: the schemas of ``train``, ``transfer``, ``sweep`` and ``certify``.

Every knob is a field here or in a plant's own schema (``env``, ``inner_loop``: the plant's
:class:`~cascade_rl.plants.EnvConfig` / :class:`~cascade_rl.plants.InnerLoopConfig` subclasses,
typed when the plant is known, see :func:`cascade_rl.config.settings.to_settings`);
``conf/*.yaml`` only picks values. Each ``check`` fails with the key, the value and what is
allowed.

The public module of the schemas, each defined in its own module:

* :mod:`cascade_rl.config.common`: what they share (seed range, device, multiplier steps,
  :class:`LoggerConfig`, :class:`EvalConfig`);
* :mod:`cascade_rl.config.training`: the training recipe (networks, PPO-Lagrangian, the
  multiplier, curriculum, shaping, exploration);
* :mod:`cascade_rl.config.constraint`: reference-variation control and certified training;
* :mod:`cascade_rl.config.train_command`: :class:`TrainConfig`;
* :mod:`cascade_rl.config.evaluation_commands`: ``transfer``, ``sweep``, ``certify`` and the
  Monte-Carlo certificate (:class:`ConfidenceConfig`).
"""

from __future__ import annotations

from cascade_rl.config.common import EvalConfig, LoggerConfig
from cascade_rl.config.constraint import (
    CONSTRAINT_KINDS,
    NO_NOISE_CERTIFICATE,
    ConstraintConfig,
    SafetyConfig,
)
from cascade_rl.config.evaluation_commands import (
    CertifyConfig,
    ConfidenceConfig,
    EvaluationCommandConfig,
    ShardConfig,
    SweepConfig,
    TransferConfig,
)
from cascade_rl.config.train_command import TrainConfig
from cascade_rl.config.training import (
    AlgoConfig,
    CurriculumConfig,
    ExplorationConfig,
    LagrangianConfig,
    PolicyConfig,
    ShapingConfig,
)

__all__ = [
    "PolicyConfig", "AlgoConfig", "LagrangianConfig", "CurriculumConfig", "ShapingConfig",
    "ExplorationConfig", "LoggerConfig",
    "EvalConfig", "TrainConfig", "TransferConfig", "SweepConfig", "ConstraintConfig",
    "SafetyConfig", "CertifyConfig", "EvaluationCommandConfig", "ConfidenceConfig",
    "ShardConfig",
    "CONSTRAINT_KINDS",
    "NO_NOISE_CERTIFICATE",
]
