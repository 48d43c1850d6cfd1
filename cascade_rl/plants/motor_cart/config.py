"""The motor cart's config schemas: ``env`` and ``inner_loop`` of ``conf/env/motor_cart.yaml``."""

from __future__ import annotations

from dataclasses import dataclass

from cascade_rl.config.checks import check_range
from cascade_rl.plants.base import EnvConfig, InnerLoopConfig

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
    force_max: float = 2.0
    motor_time_constant: float = 0.1

    def check(self, p: str) -> None:
        super().check(p)
        check_range(f"{p}.cost_margin", self.cost_margin, 0, 1)
        check_range(f"{p}.force_max", self.force_max, 0, 1000, lo_open=True)
        check_range(f"{p}.motor_time_constant", self.motor_time_constant, 0, 100, lo_open=True)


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
    command_max: float = 10.0

    def check(self, p: str, plant=None) -> None:
        super().check(p, plant)
        check_range(f"{p}.command_max", self.command_max, 0, 1e38, lo_open=True)
