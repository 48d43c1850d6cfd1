"""Cascade plants, one package each, behind one typed interface (:class:`CascadePlant`).

Built in: :mod:`cascade_rl.plants.quadrotor` and :mod:`cascade_rl.plants.motor_cart`; any
other plant is a :class:`CascadePlant` subclass named by its import path in ``env.plant``
(``docs/new_plant.md``).
"""

from cascade_rl.plants.base import CascadePlant
from cascade_rl.plants.declarations import Bounds, PlantLabels, PlantTask, SafetyModel
from cascade_rl.plants.deployment import Deployment
from cascade_rl.plants.params import PlantParams, param
from cascade_rl.plants.registry import BUILTIN, get_plant, same_plant
from cascade_rl.plants.schema import EnvConfig, GainAxis, InnerLoopConfig, bounded

__all__ = ["Bounds", "CascadePlant", "Deployment", "EnvConfig", "InnerLoopConfig", "GainAxis",
           "PlantLabels", "PlantTask", "SafetyModel", "PlantParams", "param", "bounded",
           "BUILTIN", "get_plant", "same_plant"]
