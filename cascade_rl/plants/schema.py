"""The config side of a plant: its ``env`` and ``inner_loop`` schemas' bases, range-checked
fields (:func:`bounded`) and its gain axes (``docs/new_plant.md``, "Config schemas")."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING

import torch

from cascade_rl.config.checks import check_range

if TYPE_CHECKING:
    from cascade_rl.plants.base import CascadePlant

__all__ = ["EnvConfig", "InnerLoopConfig", "GainAxis", "bounded", "as_float64", "as_decimal"]


def as_float64(x) -> torch.Tensor:
    """Gains as float64, exactly (a Python float is not rounded through float32 first)."""
    return torch.as_tensor(x, dtype=torch.float64)


def bounded(default: float, low: float | None, high: float | None, *, lo_open: bool = False):
    """A config field whose value :meth:`EnvConfig.check` / :meth:`InnerLoopConfig.check` keep in
    ``[low, high]`` (``(low, high]`` with ``lo_open``; ``None``: unbounded on that side), with
    the key, the value and the range named on failure.

    Examples:
        >>> @dataclass
        ... class MyEnv(EnvConfig):
        ...     force_max: float = bounded(2.0, 0, 100, lo_open=True)
        >>> try:
        ...     MyEnv(force_max=-1.0).check("env")
        ... except ValueError as err:
        ...     print(err)
        invalid config value env.force_max=-1.0: allowed a finite number in (0, 100]
    """
    return field(default=default, metadata={"range": (low, high, lo_open)})


def _check_bounded(config, p: str) -> None:
    for f in fields(config):
        if "range" in f.metadata:
            low, high, lo_open = f.metadata["range"]
            check_range(f"{p}.{f.name}", getattr(config, f.name), low, high, lo_open=lo_open)


def as_decimal(x) -> float:
    """A float32 parameter as the decimal it was written as (``0.05``, not ``0.0500000007``)."""
    return float(f"{float(x):.7g}")


@dataclass
class EnvConfig:
    """What every plant's env config has (a plant subclasses it with its own fields).

    Attributes:
        plant (str): the plant class (import path) or a built-in short name.
        num_envs (int): parallel training envs.
        max_steps (int): horizon T in steps.
        noise_std (float): process-noise std on the outer velocity update (0: deterministic).
        cost_margin (float): training-only tightening of the safe set (the true cost is
            evaluated on transfer).
    """

    plant: str = ""
    num_envs: int = 64
    max_steps: int = 200
    noise_std: float = 0.0
    cost_margin: float = 0.0

    def check(self, p: str) -> None:
        check_range(f"{p}.num_envs", self.num_envs, 1, 1_000_000)
        check_range(f"{p}.max_steps", self.max_steps, 1, 100_000)
        check_range(f"{p}.noise_std", self.noise_std, 0, 10)
        check_range(f"{p}.cost_margin", self.cost_margin, 0, None)
        _check_bounded(self, p)


@dataclass
class InnerLoopConfig:
    """Base of a plant's inner-loop config: the gains (named as in :attr:`CascadePlant.gains`)
    and whatever else the loop needs. ``check`` validates the gains against their axes and the
    :func:`bounded` fields against their ranges."""

    def check(self, p: str, plant: CascadePlant | None = None) -> None:
        for axis in plant.gains if plant is not None else ():
            axis.check(f"{p}.{axis.name}", getattr(self, axis.name))
        _check_bounded(self, p)


@dataclass(frozen=True)
class GainAxis:
    """One inner-loop gain: its name (the config key, the grid row key, the controller's gain),
    its heatmap label (matplotlib mathtext, with units) and its allowed range."""

    name: str
    label: str
    low: float = 0.0
    high: float = 1000.0
    low_open: bool = False

    def check(self, key: str, value) -> None:
        check_range(key, value, self.low, self.high, lo_open=self.low_open)
