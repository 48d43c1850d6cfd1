"""The config side of a plant: its ``env`` and ``inner_loop`` schemas' bases, range-checked
fields (:func:`bounded`) and its gain axes (``docs/new_plant.md``, "Config schemas")."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

from cascade_rl.config.checks import check_fields, check_range, setting

if TYPE_CHECKING:
    from cascade_rl.plants.base import CascadePlant

__all__ = ["EnvConfig", "InnerLoopConfig", "GainAxis", "bounded", "as_float64", "as_decimal"]


def as_float64(x) -> torch.Tensor:
    """Gains as float64, exactly (a Python float is not rounded through float32 first)."""
    return torch.as_tensor(x, dtype=torch.float64)


def bounded(default: float, low: float | None, high: float | None, *, lo_open: bool = False,
            help: str = ""):
    """A config field whose value :meth:`EnvConfig.check` / :meth:`InnerLoopConfig.check` keep in
    ``[low, high]`` (``(low, high]`` with ``lo_open``; ``None``: unbounded on that side), with
    the key, the value and the range named on failure; ``help`` is its line in
    ``docs/configuration.md`` (:func:`~cascade_rl.config.checks.setting`).

    Examples:
        >>> @dataclass
        ... class MyEnv(EnvConfig):
        ...     force_max: float = bounded(2.0, 0, 100, lo_open=True, help="force bound, N")
        >>> try:
        ...     MyEnv(force_max=-1.0).check("env")
        ... except ValueError as err:
        ...     print(err)
        invalid config value env.force_max=-1.0: allowed a finite number in (0, 100]
    """
    return setting(default, help, low=low, high=high, lo_open=lo_open)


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

    plant: str = setting("", "the plant: a built-in short name (`quadrotor`, `motor_cart`) or "
                         "the import path of a `CascadePlant` subclass (docs/new_plant.md); it "
                         "chooses the schemas of `env` and `inner_loop`")
    num_envs: int = setting(64, "parallel envs in training (batch size)", low=1, high=1_000_000)
    max_steps: int = setting(200, "horizon T in steps", low=1, high=100_000)
    noise_std: float = setting(0.0, "process-noise std on the outer velocity update, per step, "
                               "in both models (0: deterministic, L infinite)", low=0, high=10)
    cost_margin: float = setting(0.0, "training-only tightening of the safe set; ignored by "
                                 "transfer/sweep/certify (the true cost)", low=0)

    def check(self, p: str) -> None:
        check_fields(self, p)


@dataclass
class InnerLoopConfig:
    """Base of a plant's inner-loop config: the gains (named as in :attr:`CascadePlant.gains`)
    and whatever else the loop needs. ``check`` validates the gains against their axes and the
    :func:`bounded` fields against their ranges."""

    def check(self, p: str, plant: CascadePlant | None = None) -> None:
        for axis in plant.gains if plant is not None else ():
            axis.check(f"{p}.{axis.name}", getattr(self, axis.name))
        check_fields(self, p)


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
