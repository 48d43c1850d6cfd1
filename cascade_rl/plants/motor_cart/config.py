"""The motor cart's config schemas: ``env`` and ``inner_loop`` of ``conf/env/motor_cart.yaml``."""

from __future__ import annotations

from dataclasses import dataclass

from cascade_rl.config.checks import setting
from cascade_rl.plants.schema import EnvConfig, InnerLoopConfig, bounded

__all__ = ["MotorCartEnvConfig", "MotorCartInnerLoopConfig"]


@dataclass
class MotorCartEnvConfig(EnvConfig):
    """The motor-driven cart (``docs/motor_cart.md``)."""

    plant: str = "motor_cart"
    max_steps: int = 100
    noise_std: float = setting(0.0, "velocity noise std, m/s per step, in both models (0: "
                               "deterministic, L infinite)", low=0, high=10)
    cost_margin: float = bounded(0.0, 0, 1, help="training-only tightening of the safe set, m "
                                 "(cost `1{x > 1 - m}`); ignored by transfer/sweep/certify")
    force_max: float = bounded(2.0, 0, 1000, lo_open=True, help="force-reference bound of the "
                               "env, N (action `f* ∈ [-force_max, force_max]`)")
    motor_time_constant: float = bounded(0.1, 0, 100, lo_open=True,
                                         help="motor lag tau of the full-order cart, s")


@dataclass
class MotorCartInnerLoopConfig(InnerLoopConfig):
    """PI force loop."""

    k_p: float = setting(1.0, "PI proportional gain (u = k_p e + k_i q, e = f* - f)")
    k_i: float = setting(8.0, "PI integral gain, 1/s")
    command_max: float = bounded(10.0, 0, 1e38, lo_open=True,
                                 help="motor-command limit of the full plant, N (up to 1e38)")
