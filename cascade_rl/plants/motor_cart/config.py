"""The motor cart's config schemas: ``env`` and ``inner_loop`` of ``conf/env/motor_cart.yaml``."""

from __future__ import annotations

from dataclasses import dataclass

from cascade_rl.plants.schema import EnvConfig, InnerLoopConfig, bounded

__all__ = ["MotorCartEnvConfig", "MotorCartInnerLoopConfig"]


@dataclass
class MotorCartEnvConfig(EnvConfig):
    """The motor-driven cart (``docs/motor_cart.md``); ``cost_margin`` in m.

    Attributes:
        force_max (float): force-reference bound in N.
        motor_time_constant (float): motor lag tau in s.
    """

    plant: str = "motor_cart"
    max_steps: int = 100
    cost_margin: float = bounded(0.0, 0, 1)
    force_max: float = bounded(2.0, 0, 1000, lo_open=True)
    motor_time_constant: float = bounded(0.1, 0, 100, lo_open=True)


@dataclass
class MotorCartInnerLoopConfig(InnerLoopConfig):
    """PI force loop.

    Attributes:
        k_p (float): proportional gain (dimensionless).
        k_i (float): integral gain in 1/s.
        command_max (float): motor-command limit of the full plant in N (up to 1e38).
    """

    k_p: float = 1.0
    k_i: float = 8.0
    command_max: float = bounded(10.0, 0, 1e38, lo_open=True)
