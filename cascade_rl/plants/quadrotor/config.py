"""The quadrotor's config schemas: ``env`` and ``inner_loop`` of ``conf/env/quadrotor*.yaml``."""

from __future__ import annotations

import math
from dataclasses import dataclass

from cascade_rl.config.checks import check_choice, check_range
from cascade_rl.plants.base import EnvConfig, InnerLoopConfig

__all__ = ["QuadrotorEnvConfig", "QuadrotorInnerLoopConfig"]


@dataclass
class QuadrotorEnvConfig(EnvConfig):
    """The planar quadrotor task (``docs/spec.md`` §1-§2); ``cost_margin`` in m.

    Attributes:
        dF_max (float): thrust-increment bound in N (< m g).
        theta_max (float): pitch-reference bound in rad.
    """

    plant: str = "quadrotor"
    dF_max: float = 5.0
    theta_max: float = 0.5

    def check(self, p: str) -> None:
        super().check(p)
        check_range(f"{p}.cost_margin", self.cost_margin, 0, 9)
        check_range(f"{p}.dF_max", self.dF_max, 0, 9.81, lo_open=True)
        check_range(f"{p}.theta_max", self.theta_max, 0, math.pi / 2, lo_open=True)


@dataclass
class QuadrotorInnerLoopConfig(InnerLoopConfig):
    """PD pitch loop and reference-rate filter (``docs/spec.md`` §3).

    Attributes:
        omega_n (float): natural frequency in rad/s.
        zeta (float): damping ratio.
        time_constant (float): filter ``T_f`` in s.
        reset_mode (str): filter reset, ``"hold"`` or ``"zero"``.
        moment_max (float): pitch-moment limit of the full plant in N·m; up to 1e38 (float32)
            to let an unstable loop run to non-finite values instead of saturating.
    """

    omega_n: float = 6.0
    zeta: float = 0.7
    time_constant: float = 0.1
    reset_mode: str = "hold"
    moment_max: float = 10.0

    def check(self, p: str, plant=None) -> None:
        super().check(p, plant)
        check_range(f"{p}.time_constant", self.time_constant, 0, None, lo_open=True)
        check_choice(f"{p}.reset_mode", self.reset_mode, ("hold", "zero"))
        check_range(f"{p}.moment_max", self.moment_max, 0, 1e38, lo_open=True)
