"""Resolves ``env.plant`` to a :class:`~cascade_rl.plants.CascadePlant` (no registration step).

``env.plant`` is either the short name of a built-in plant (:data:`BUILTIN`) or the import path
of a plant class, ``package.module.ClassName`` or ``package.module:ClassName``; the class is
imported when it is first asked for. Nothing is registered at import time.

Only a plant the user selects (the command line, a config file the user composes) is ever
imported. A plant *named in a file* (a policy's metadata, a checkpoint, a stored run config, a
``sweep.json``) is data: it is compared as a string with the selected plant by
:func:`same_plant` and never imported, so a file cannot make the project run a module it names.

Examples:
    >>> get_plant("motor_cart").gain_names
    ('k_p', 'k_i')
    >>> get_plant("cascade_rl.plants.quadrotor.QuadrotorPlant").name
    'quadrotor'
    >>> same_plant("quadrotor", "cascade_rl.plants.quadrotor:QuadrotorPlant")
    True
    >>> same_plant("evilplant.EvilPlant", "quadrotor")  # compared, never imported
    False
"""

from __future__ import annotations

import functools
import importlib

from cascade_rl.plants.base import CascadePlant, declaration_errors

__all__ = ["BUILTIN", "get_plant", "plant_path", "same_plant"]

#: The plants that ship with cascade_rl: short name -> import path.
BUILTIN = {
    "quadrotor": "cascade_rl.plants.quadrotor.QuadrotorPlant",
    "motor_cart": "cascade_rl.plants.motor_cart.MotorCartPlant",
}


def plant_path(plant: str) -> str:
    """The canonical import path ``package.module.ClassName`` of a plant name (a built-in short
    name or either import-path form), by string rewriting only: nothing is imported."""
    path = BUILTIN.get(plant, plant)
    return path.replace(":", ".")


def same_plant(named: object, selected: str, selected_name: str | None = None) -> bool:
    """Whether ``named`` (a plant name read from a file: any value) is the plant ``selected``
    (``env.plant`` of the config) — a string comparison of canonical paths
    (:func:`plant_path`), or of ``named`` with ``selected_name`` (the selected plant's
    :attr:`~cascade_rl.plants.CascadePlant.name`). ``named`` is never imported."""
    if not isinstance(named, str):
        return False
    return (plant_path(named) == plant_path(selected)
            or (selected_name is not None and named == selected_name))


@functools.cache
def get_plant(plant: str) -> CascadePlant:
    """The plant named by ``plant`` (a built-in short name or an import path), one instance
    per name. Call it only on a plant the user selected (``env.plant`` of the composed
    config), never on a name read from a file: use :func:`same_plant` for those.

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
    except Exception as err:  # noqa: BLE001 -- a SyntaxError or any error raised at import
        raise ValueError(f"cannot import plant {plant!r}: its module raises "
                         f"{type(err).__name__} at import ({err})") from None
    if not (isinstance(cls, type) and issubclass(cls, CascadePlant)):
        raise ValueError(f"plant {plant!r} is {cls!r}, not a CascadePlant subclass")
    errors = declaration_errors(cls)
    if errors:
        raise ValueError(f"plant {plant!r} ({cls.__name__}) does not declare "
                         f"{', '.join(errors)} (docs/new_plant.md, 'The plant class')")
    return cls()
