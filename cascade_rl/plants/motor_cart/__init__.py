"""The motor-driven cart (``docs/motor_cart.md``): physics, envs, closed loop, configs, plant."""

from cascade_rl.plants.motor_cart.config import MotorCartEnvConfig, MotorCartInnerLoopConfig
from cascade_rl.plants.motor_cart.envs import (
    FullMotorCartEnv,
    ReducedMotorCartEnv,
    reduced_action_spec,
)
from cascade_rl.plants.motor_cart.physics import MotorCartParams, MotorCartTask
from cascade_rl.plants.motor_cart.plant import MotorCartPlant, make_closed_loop_env

__all__ = [
    "MotorCartPlant",
    "MotorCartEnvConfig",
    "MotorCartInnerLoopConfig",
    "MotorCartParams",
    "MotorCartTask",
    "ReducedMotorCartEnv",
    "FullMotorCartEnv",
    "make_closed_loop_env",
    "reduced_action_spec",
]
