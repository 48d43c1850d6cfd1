"""What every cascade plant's TorchRL envs share: the env base and the closed-loop wrapper.

:class:`ReducedEnv` and :class:`FullEnv` step any plant's :class:`CascadePhysics`; the plants'
physics and closed loops live with the plants (``cascade_rl.plants.quadrotor``,
``cascade_rl.plants.motor_cart``).
"""

from cascade_rl.envs.base import INNER_STATE, OUTER_STATE, CascadeEnvBase
from cascade_rl.envs.closed_loop import ClosedLoopEnv, check_gain_shapes
from cascade_rl.envs.physics import CascadePhysics
from cascade_rl.envs.plant_env import FullEnv, ReducedEnv
from cascade_rl.envs.step import TensorStep, tensor_step

__all__ = ["CascadeEnvBase", "ClosedLoopEnv", "check_gain_shapes", "OUTER_STATE",
           "INNER_STATE", "TensorStep", "tensor_step", "CascadePhysics", "ReducedEnv", "FullEnv"]
