"""The schema of a declared model mismatch (``mismatch=``, ``domain_randomisation``).

A :class:`MismatchConfig` describes the *distribution* of the plant the policy runs on, as
opposed to the nominal model its controller is designed from (``docs/mismatch.md``). Every
episode draws its own plant from it, i.i.d. and independently of its initial condition
(:func:`cascade_rl.plants.mismatch.draw_deployment`). Each entry is either a fixed value or a
uniform range:

* ``params``: the plant's parameters that its declaration lets vary (``varies=True``; the
  quadrotor's ``mass``, ``inertia`` and ``noise_std``), by name (``"*"``: every one of them
  with a non-zero nominal value not named otherwise; relative widths only). A number ``r``
  is a range *relative to the nominal value* ``x0``: uniform on ``[x0 (1 - r), x0 (1 + r)]``
  (``mass: 0.2`` is the nominal mass ±20 %); a mapping ``{low: a, high: b}`` is an absolute
  range in the parameter's unit (``low == high``: one fixed value,
  ``mass: {low: 1.2, high: 1.2}``).
* ``actuator_lag`` (s): time constant of a first-order lag of the inner loop's control input;
  a number (fixed) or ``[low, high]`` (uniform).
* ``measurement_delay`` (whole steps): delay of the inner-state measurement the inner loop
  reads; an integer (fixed) or ``[low, high]`` (uniform on the integers low..high).
* ``measurement_noise``: std of Gaussian noise on that measurement, in the inner state's units
  (rad, rad/s for the quadrotor); a number (fixed) or ``[low, high]`` (uniform std).

The defaults are the nominal plant (no mismatch). What a plant allows (names, physical bounds)
is checked once the plant is known: :func:`cascade_rl.plants.mismatch.resolve_mismatch`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from cascade_rl.config.checks import fail, setting

__all__ = ["MismatchConfig", "check_mismatch_shape", "scalar_range", "DEFAULT_LADDER"]


@dataclass
class MismatchConfig:
    """A declared distribution of the deployed plant (module docstring; ``docs/mismatch.md``)."""

    name: str = setting("none", "label of the distribution (the option's name), shown in the "
                        "certificate's scope line, sweep.json's settings and the figures")
    params: Any = setting(None, "null (none drawn) or parameter name -> relative half-width r "
                                "(uniform on nominal*[1-r, 1+r]) or {low, high} (absolute, "
                                "the parameter's unit); only parameters the plant declares "
                                "varies=True; '*': every one of them")
    actuator_lag: Any = setting(0.0, "first-order lag of the inner loop's control input, s: a "
                                     "number or [low, high] (uniform)")
    measurement_delay: Any = setting(0, "delay of the inner-state measurement, whole steps: an "
                                        "integer or [low, high] (uniform integer)")
    measurement_noise: Any = setting(0.0, "std of Gaussian noise on the inner-state measurement "
                                          "(inner state's units): a number or [low, high] "
                                          "(uniform)")

    def check(self, p: str) -> None:
        """The plant-neutral checks (types, signs, whole steps); the plant's names and
        bounds: :func:`~cascade_rl.plants.mismatch.resolve_mismatch`."""
        check_mismatch_shape(self, p)


def _number(key: str, value, allowed: str) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok or not math.isfinite(value):
        fail(key, value, allowed)
    return float(value)


def scalar_range(key: str, value, *, integer: bool = False, unit: str = "") -> tuple:
    """``(low, high)`` of a fixed value or a ``[low, high]`` list, each >= 0 (``integer``:
    whole numbers).

    Raises:
        ConfigError: naming ``key``, the value and what is allowed.

    Examples:
        >>> scalar_range("mismatch.actuator_lag", [0.0, 0.04])
        (0.0, 0.04)
        >>> scalar_range("mismatch.measurement_delay", 1.5, integer=True)
        Traceback (most recent call last):
        ...
        cascade_rl.config.checks.ConfigError: invalid config value \
mismatch.measurement_delay=1.5: allowed a whole number of steps >= 0 or [low, high] of them
    """
    what = ("a whole number of steps >= 0 or [low, high] of them" if integer
            else f"a finite number >= 0{' ' + unit if unit else ''} or [low, high] with "
                 "0 <= low <= high")
    shown = list(value) if isinstance(value, (list, tuple)) else value
    items = list(value) if isinstance(value, (list, tuple)) else [value, value]
    if len(items) != 2:
        fail(key, shown, what)
    out = []
    for v in items:
        x = _number(key, v, what) if not isinstance(v, bool) else fail(key, shown, what)
        if x < 0 or (integer and not x.is_integer()):
            fail(key, shown, what)
        out.append(int(x) if integer else x)
    if out[0] > out[1]:
        fail(key, shown, what)
    return tuple(out)


def check_mismatch_shape(cfg: MismatchConfig, p: str) -> None:
    """Types and signs of a :class:`MismatchConfig` that need no plant."""
    if not isinstance(cfg.name, str) or not cfg.name:
        fail(f"{p}.name", cfg.name, "a non-empty label")
    if cfg.params is None:
        return _check_scalars(cfg, p)
    if not isinstance(cfg.params, dict):
        fail(f"{p}.params", cfg.params, "a mapping parameter name -> relative half-width or "
                                        "{low, high}")
    for name, spec in cfg.params.items():
        key = f"{p}.params.{name}"
        if isinstance(spec, dict):
            extra = sorted(set(spec) - {"low", "high"})
            if extra or set(spec) != {"low", "high"}:
                fail(key, spec, "{low: a, high: b} (absolute, the parameter's unit) or a "
                                "relative half-width in [0, 1)")
            lo = _number(f"{key}.low", spec["low"], "a finite number")
            hi = _number(f"{key}.high", spec["high"], "a finite number")
            if lo > hi:
                fail(key, spec, "{low: a, high: b} with a <= b")
        else:
            r = _number(key, spec, "a relative half-width r in [0, 1) (uniform on "
                                   "nominal*[1-r, 1+r]) or {low, high}")
            if not 0 <= r < 1:
                fail(key, spec, "a relative half-width r in [0, 1) (uniform on nominal*[1-r, "
                                "1+r]; r >= 1 reaches a non-positive value) or {low, high}")
    _check_scalars(cfg, p)


def _check_scalars(cfg: MismatchConfig, p: str) -> None:
    scalar_range(f"{p}.actuator_lag", cfg.actuator_lag, unit="s")
    scalar_range(f"{p}.measurement_delay", cfg.measurement_delay, integer=True)
    scalar_range(f"{p}.measurement_noise", cfg.measurement_noise)


def _level(name: str, rel: float = 0.0, lag: float = 0.0, noise: float = 0.0,
           delay: int = 0) -> MismatchConfig:
    params = {"*": rel} if rel else None
    return MismatchConfig(name=name, params=params, actuator_lag=lag, measurement_delay=delay,
                          measurement_noise=noise)


#: The default ladder: one component at a time, then together; ``params: {"*": r}`` is every
#: parameter the plant declares to vary with a non-zero nominal value (the quadrotor's mass
#: and inertia), each within ±r of nominal.
DEFAULT_LADDER = (
    _level("none"),
    _level("params_10", rel=0.1), _level("params_20", rel=0.2), _level("params_30", rel=0.3),
    _level("lag_20ms", lag=0.02), _level("lag_40ms", lag=0.04),
    _level("noise_0.01", noise=0.01), _level("noise_0.02", noise=0.02),
    _level("delay_1", delay=1),
    _level("flight", rel=0.2, lag=0.02, noise=0.01),
    _level("severe", rel=0.3, lag=0.04, noise=0.02, delay=1),
)
