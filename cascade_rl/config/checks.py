"""Range and choice checks of config values; every failure names the key, the value and what
is allowed (``ConfigError``, a ``ValueError``)."""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any

__all__ = ["ConfigError", "fail", "check_range", "check_choice", "check_list", "setting",
           "check_fields", "help_of"]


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


def setting(default: Any, help: str, *, low=None, high=None, lo_open: bool = False,
            hi_open: bool = False, choices=None):
    """A schema field: its default (the value the default command runs), its ``help`` (the
    configuration reference's "meaning") and, optionally, the range or the choices
    :func:`check_fields` keeps it in. A list, dict or dataclass default is copied per instance.

    Examples:
        >>> @dataclasses.dataclass
        ... class C:
        ...     n: int = setting(4, "how many", low=1)
        >>> try:
        ...     check_fields(C(n=0), "c")
        ... except ConfigError as err:
        ...     print(err)
        invalid config value c.n=0: allowed a finite number in [1, inf)
        >>> help_of(C, "n")
        'how many'
    """
    meta = {"help": help}
    if low is not None or high is not None:
        meta["range"] = (low, high, lo_open, hi_open)
    if choices is not None:
        meta["choices"] = tuple(choices)
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _declared(schema, name: str, what: str):
    """``what`` (``"help"``, ``"range"``, ``"choices"``) of field ``name`` as the nearest class
    of ``schema``'s MRO declares it (a subclass that only changes a default keeps its base's)."""
    cls = schema if isinstance(schema, type) else type(schema)
    for base in cls.__mro__:
        f = getattr(base, "__dataclass_fields__", {}).get(name)
        if f is not None and f.metadata.get(what) is not None:
            return f.metadata[what]
    return None


def check_fields(config, p: str) -> None:
    """Checks every field of the dataclass instance ``config`` declared with a range or choices
    (:func:`setting`); ``p`` is its key prefix. ``None`` passes a range (an optional key)."""
    for f in dataclasses.fields(config):
        key, value = f"{p}.{f.name}" if p else f.name, getattr(config, f.name)
        interval, choices = _declared(config, f.name, "range"), _declared(config, f.name, "choices")
        if interval is not None and value is not None:
            low, high, lo_open, hi_open = interval
            check_range(key, value, low, high, lo_open=lo_open, hi_open=hi_open)
        if choices is not None:
            check_choice(key, value, choices)


def help_of(schema, name: str) -> str:
    """The ``help`` of field ``name`` of the dataclass (or instance) ``schema`` (or of the base
    that declares the field).

    Raises:
        KeyError: it has none.
    """
    text = _declared(schema, name, "help")
    if not text:
        cls = schema if isinstance(schema, type) else type(schema)
        raise KeyError(f"{cls.__name__}.{name} has no help (declare it with setting())")
    return text
