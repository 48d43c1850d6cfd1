"""The quadrotor's config schemas: ``env`` and ``inner_loop`` of ``conf/env/quadrotor*.yaml``."""

from __future__ import annotations

import math
from dataclasses import dataclass

from cascade_rl.config.checks import check_choice
from cascade_rl.plants.schema import EnvConfig, InnerLoopConfig, bounded

__all__ = ["QuadrotorEnvConfig", "QuadrotorInnerLoopConfig"]


@dataclass
class QuadrotorEnvConfig(EnvConfig):
    """The planar quadrotor task (``docs/spec.md`` §1-§2); ``cost_margin`` in m.

    Attributes:
        dF_max (float): thrust-increment bound in N (< m g).
        theta_max (float): pitch-reference bound in rad.
    """

    plant: str = "quadrotor"
    cost_margin: float = bounded(0.0, 0, 9)
    dF_max: float = bounded(5.0, 0, 9.81, lo_open=True)
    theta_max: float = bounded(0.5, 0, math.pi / 2, lo_open=True)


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
    time_constant: float = bounded(0.1, 0, None, lo_open=True)
    reset_mode: str = "hold"
    moment_max: float = bounded(10.0, 0, 1e38, lo_open=True)

    def check(self, p: str, plant=None) -> None:
        super().check(p, plant)
        check_choice(f"{p}.reset_mode", self.reset_mode, ("hold", "zero"))
