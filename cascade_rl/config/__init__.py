"""Configs: range checks, the command schemas, and composed config -> typed settings.

``cascade_rl.config.settings`` (``to_settings``, ``register_configs``) is imported on its own:
it needs the plants, which need these checks.
"""

from cascade_rl.config.checks import ConfigError
from cascade_rl.config.schema import (
    AlgoConfig,
    CertifyConfig,
    ConstraintConfig,
    CurriculumConfig,
    EvalConfig,
    ExplorationConfig,
    LagrangianConfig,
    LoggerConfig,
    PolicyConfig,
    SafetyConfig,
    ShapingConfig,
    SweepConfig,
    TrainConfig,
    TransferConfig,
)

__all__ = [
    "ConfigError", "PolicyConfig", "AlgoConfig", "LagrangianConfig", "CurriculumConfig",
    "LoggerConfig", "EvalConfig", "TrainConfig", "TransferConfig", "SweepConfig",
    "ConstraintConfig", "SafetyConfig", "CertifyConfig", "ShapingConfig", "ExplorationConfig",
]
