"""The planar quadrotor (``docs/spec.md``): physics, envs, closed loop, configs, plant.

Examples:
    >>> from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv, make_closed_loop_env
    >>> make_closed_loop_env(2).action_spec == ReducedQuadrotorEnv(batch_size=[2]).action_spec
    True
"""

from cascade_rl.plants.quadrotor.config import QuadrotorEnvConfig, QuadrotorInnerLoopConfig
from cascade_rl.plants.quadrotor.envs import (
    FullQuadrotorEnv,
    ReducedQuadrotorEnv,
    reduced_action_spec,
)
from cascade_rl.plants.quadrotor.physics import QuadrotorParams, QuadrotorTask
from cascade_rl.plants.quadrotor.plant import QuadrotorPlant, make_closed_loop_env

__all__ = [
    "QuadrotorPlant",
    "QuadrotorEnvConfig",
    "QuadrotorInnerLoopConfig",
    "QuadrotorParams",
    "QuadrotorTask",
    "ReducedQuadrotorEnv",
    "FullQuadrotorEnv",
    "make_closed_loop_env",
    "reduced_action_spec",
]
