"""Resolves ``env.plant`` to a :class:`~cascade_rl.plants.CascadePlant` (no registration step).

``env.plant`` is either the short name of a built-in plant (:data:`BUILTIN`) or the import path
of a plant class, ``package.module.ClassName`` or ``package.module:ClassName``; the class is
imported when it is first asked for. Nothing is registered at import time.

Examples:
    >>> get_plant("motor_cart").gain_names
    ('k_p', 'k_i')
    >>> get_plant("cascade_rl.plants.quadrotor.QuadrotorPlant").name
    'quadrotor'
"""

from __future__ import annotations

import functools
import importlib

from cascade_rl.plants.base import CascadePlant, declaration_errors

__all__ = ["BUILTIN", "get_plant"]

#: The plants that ship with cascade_rl: short name -> import path.
BUILTIN = {
    "quadrotor": "cascade_rl.plants.quadrotor.QuadrotorPlant",
    "motor_cart": "cascade_rl.plants.motor_cart.MotorCartPlant",
}


@functools.cache
def get_plant(plant: str) -> CascadePlant:
    """The plant named by ``plant`` (a built-in short name or an import path), one instance
    per name.

    Raises:
        ValueError: the name does not import, is not a :class:`CascadePlant` subclass, or the
            class leaves out something a plant declares or declares it as the wrong kind (every
            such piece named at once).
    """
    path = BUILTIN.get(plant, plant)
    module_name, sep, attr = path.rpartition(":") if ":" in path else path.rpartition(".")
    if not module_name or not attr:
        raise ValueError(f"unknown plant {plant!r}: use one of {sorted(BUILTIN)} or an import "
                         "path 'package.module.ClassName'")
    try:
        cls = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"cannot import plant {plant!r} ({err}): use one of {sorted(BUILTIN)} "
                         "or an importable 'package.module.ClassName'") from None
    if not (isinstance(cls, type) and issubclass(cls, CascadePlant)):
        raise ValueError(f"plant {plant!r} is {cls!r}, not a CascadePlant subclass")
    errors = declaration_errors(cls)
    if errors:
        raise ValueError(f"plant {plant!r} ({cls.__name__}) does not declare "
                         f"{', '.join(errors)} (docs/new_plant.md, 'The plant class')")
    return cls()
