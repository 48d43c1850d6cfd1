"""Range and choice checks of config values; every failure names the key, the value and what
is allowed (``ConfigError``, a ``ValueError``)."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["ConfigError", "fail", "check_range", "check_choice", "check_list"]


class ConfigError(ValueError):
    """An invalid config value: the message names the key, the value and what is allowed."""


def fail(key: str, value: Any, allowed: str) -> None:
    """Raises :class:`ConfigError` for ``key=value``."""
    raise ConfigError(f"invalid config value {key}={value!r}: allowed {allowed}")


def check_range(key, value, lo=None, hi=None, *, lo_open=False, hi_open=False) -> None:
    """``value`` must be a finite number in the interval; ``None`` bounds are infinite.

    Examples:
        >>> check_range("env.max_steps", 0, 1, 100)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        cascade_rl.config.checks.ConfigError: invalid config value env.max_steps=0: allowed ...
    """
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        left = "-inf" if lo is None else f"{lo}"
        right = "inf" if hi is None else f"{hi}"
        fail(key, value, f"a finite number in {'(' if lo_open or lo is None else '['}{left}, "
                         f"{right}{')' if hi_open or hi is None else ']'}")


def check_choice(key, value, choices) -> None:
    """``value`` must be one of ``choices``."""
    if value not in choices:
        fail(key, value, f"one of {list(choices)}")


def check_list(key, values, lo=None, hi=None, *, lo_open=False, distinct=True) -> None:
    """A non-empty list of numbers each in the interval (and distinct, by default)."""
    if not values:
        fail(key, values, "a non-empty list")
    for v in values:
        check_range(key, v, lo, hi, lo_open=lo_open)
    if distinct and len(set(values)) != len(values):
        fail(key, list(values), "distinct values")
