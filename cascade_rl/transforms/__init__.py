"""TorchRL transforms for cascade plants: reference-rate filter, inner loops, curriculum, cost sum,
training-only task shaping.

Nothing here knows a plant: layouts and plant numbers are arguments that each plant's factory
supplies (``cascade_rl.plants.<plant>``).
"""

from cascade_rl.transforms.controller import InnerLoopController
from cascade_rl.transforms.cost_sum import CostSum
from cascade_rl.transforms.curriculum import InitialStateCurriculum
from cascade_rl.transforms.deployment import ActuatorLag, MeasurementDelay, MeasurementNoise
from cascade_rl.transforms.inner_loop import InnerLoop
from cascade_rl.transforms.pd import PDController, PDInnerLoop
from cascade_rl.transforms.pi import PIController, PIInnerLoop
from cascade_rl.transforms.reference_rate import ReferenceRateFilter
from cascade_rl.transforms.shaping import GoalShaping, LookaheadCost

__all__ = [
    "ActuatorLag",
    "MeasurementDelay",
    "MeasurementNoise",
    "CostSum",
    "GoalShaping",
    "InitialStateCurriculum",
    "InnerLoop",
    "InnerLoopController",
    "LookaheadCost",
    "PDController",
    "PDInnerLoop",
    "PIController",
    "PIInnerLoop",
    "ReferenceRateFilter",
]
