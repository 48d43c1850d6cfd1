"""Cascade plants, one package each, behind one typed interface (:class:`CascadePlant`).

Built in: :mod:`cascade_rl.plants.quadrotor` and :mod:`cascade_rl.plants.motor_cart`; any
other plant is a :class:`CascadePlant` subclass named by its import path in ``env.plant``
(``docs/new_plant.md``).
"""

from cascade_rl.plants.base import (
    CascadePlant,
    EnvConfig,
    GainAxis,
    InnerLoopConfig,
    PlantLabels,
    PlantTask,
    SafetyModel,
    bounded,
)
from cascade_rl.plants.params import PlantParams
from cascade_rl.plants.registry import BUILTIN, get_plant

__all__ = ["CascadePlant", "EnvConfig", "InnerLoopConfig", "GainAxis", "PlantLabels", "PlantTask",
           "SafetyModel", "PlantParams", "bounded", "BUILTIN", "get_plant"]
