"""TorchRL envs for cascade plants."""

from cascade_rl.envs.base import CascadeEnvBase
from cascade_rl.envs.closed_loop import make_closed_loop_env  # noqa: I001 (needs the envs)
from cascade_rl.envs.motor_cart import (
    FullMotorCartEnv,
    ReducedMotorCartEnv,
    make_motor_cart_closed_loop_env,
)
from cascade_rl.envs.quadrotor import FullQuadrotorEnv, ReducedQuadrotorEnv

__all__ = [
    "CascadeEnvBase",
    "FullQuadrotorEnv",
    "ReducedQuadrotorEnv",
    "make_closed_loop_env",
    "FullMotorCartEnv",
    "ReducedMotorCartEnv",
    "make_motor_cart_closed_loop_env",
]
