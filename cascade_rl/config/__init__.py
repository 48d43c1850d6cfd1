"""Configs: range checks and the command schemas (each defined in its own module: ``common``,
``training``, ``constraint``, ``train_command``, ``evaluation_commands``).

``cascade_rl.config.settings`` (``to_settings``, ``register_configs``) is imported on its own:
it needs the plants, which need these checks.
"""

from cascade_rl.config.checks import ConfigError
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
    LadderConfig,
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
    "ConfigError", "PolicyConfig", "AlgoConfig", "LagrangianConfig", "CurriculumConfig",
    "ShapingConfig", "ExplorationConfig", "LoggerConfig", "EvalConfig", "TrainConfig",
    "TransferConfig", "SweepConfig", "ConstraintConfig", "SafetyConfig", "CertifyConfig",
    "EvaluationCommandConfig", "ConfidenceConfig", "ShardConfig", "LadderConfig",
    "CONSTRAINT_KINDS",
    "NO_NOISE_CERTIFICATE",
]
