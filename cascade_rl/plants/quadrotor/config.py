"""The quadrotor's config schemas: ``env`` and ``inner_loop`` of ``conf/env/quadrotor*.yaml``."""

from __future__ import annotations

import math
from dataclasses import dataclass

from cascade_rl.config.checks import setting
from cascade_rl.plants.schema import EnvConfig, InnerLoopConfig, bounded

__all__ = ["QuadrotorEnvConfig", "QuadrotorInnerLoopConfig"]


@dataclass
class QuadrotorEnvConfig(EnvConfig):
    """The planar quadrotor task (``docs/spec.md`` §1-§2)."""

    plant: str = "quadrotor"
    noise_std: float = setting(0.0, "velocity noise std sigma_v, m/s per step, in both models "
                               "(0: deterministic, L infinite)", low=0, high=10)
    cost_margin: float = bounded(0.0, 0, 9, help="training-only tightening of the safe set, m "
                                 "(cost `1{p_x > 9 - m}`); ignored by transfer/sweep/certify")
    dF_max: float = bounded(5.0, 0, 9.81, lo_open=True, help="thrust-increment bound of the env, "
                            "N (action `dF ∈ [-dF_max, dF_max]`, < m g)")
    theta_max: float = bounded(0.5, 0, math.pi / 2, lo_open=True, help="pitch-reference bound of "
                               "the env, rad (action `theta* ∈ [-theta_max, theta_max]`)")


@dataclass
class QuadrotorInnerLoopConfig(InnerLoopConfig):
    """PD pitch loop and reference-rate filter (``docs/spec.md`` §3)."""

    omega_n: float = setting(6.0, "PD natural frequency, rad/s (K_p = J omega_n^2)")
    zeta: float = setting(0.7, "PD damping ratio (K_d = 2 J zeta omega_n)")
    time_constant: float = bounded(0.1, 0, None, lo_open=True,
                                   help="reference-rate filter time constant T_f, s")
    reset_mode: str = setting("hold", "filter reset: `hold` (theta*_{-1} = theta*_0) or `zero`",
                              choices=("hold", "zero"))
    moment_max: float = bounded(10.0, 0, 1e38, lo_open=True, help="pitch-moment limit of the "
                                "full plant, N·m (up to 1e38, float32: an unstable loop then runs "
                                "to non-finite values instead of saturating)")
