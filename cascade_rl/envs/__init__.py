"""What every cascade plant's TorchRL envs share: the env base and the closed-loop wrapper.

The plants' own envs live with the plants (``cascade_rl.plants.quadrotor``,
``cascade_rl.plants.motor_cart``).
"""

from cascade_rl.envs.base import INNER_STATE, OUTER_STATE, CascadeEnvBase
from cascade_rl.envs.closed_loop import ClosedLoopEnv, check_gain_shapes
from cascade_rl.envs.step import TensorStep, tensor_step

__all__ = ["CascadeEnvBase", "ClosedLoopEnv", "check_gain_shapes", "OUTER_STATE",
           "INNER_STATE", "TensorStep", "tensor_step"]
