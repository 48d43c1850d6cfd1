"""A plant's physical parameters, each declared once with its unit and physical range.

A plant's :class:`PlantParams` subclass declares every field with :func:`param`::

    @dataclass
    class MotorParams(PlantParams):
        inertia: float | Tensor = param(0.01, unit="kg m^2", varies=True, certificate=True)
        noise_std: float | Tensor = param(0.0, unit="rad/s per step", low_open=False)

The declaration is the one source of the field's range: every value (direct construction, a
config value, a mismatch draw) is validated against it, with one ``ValueError`` naming the field,
the value and the range. ``varies=True`` marks what a mismatch distribution may draw
(``docs/new_plant.md``, "Parameters"); ``certificate=True`` marks what the analytic certificate's
terms (the error dynamics, the Lipschitz constant) are computed from, so that a deployment that
draws it is not certified with the nominal terms
(:meth:`~cascade_rl.plants.deployment.Deployment.loop_changes`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import torch

from cascade_rl.validation import as_float_tensor

__all__ = ["PlantParams", "ParamSpec", "param"]

#: the metadata key of a :func:`param` declaration
_KEY = "cascade_rl.param"


@dataclass(frozen=True)
class ParamSpec:
    """One parameter's declaration (what :func:`param` stores; see there)."""

    name: str
    default: float
    unit: str = ""
    low: float | None = 0.0
    low_open: bool = True
    high: float | None = None
    high_open: bool = False
    varies: bool = False
    certificate: bool = False
    help: str = ""

    @property
    def range_text(self) -> str:
        """The allowed range as a message shows it: ``"> 0"``, ``">= 0"``, ``"in (0, 10]"``."""
        if self.high is None:
            if self.low is None:
                return "finite"
            return f"{'>' if self.low_open else '>='} {self.low:g}"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        return (f"in {'(' if self.low_open or self.low is None else '['}{lo}, {self.high:g}"
                f"{')' if self.high_open else ']'}")

    def contains(self, t: torch.Tensor) -> torch.Tensor:
        """Elementwise: finite and within the range (a bool tensor of ``t``'s shape)."""
        ok = torch.isfinite(t)
        if self.low is not None:
            ok &= (t > self.low) if self.low_open else (t >= self.low)
        if self.high is not None:
            ok &= (t < self.high) if self.high_open else (t <= self.high)
        return ok

    def check(self, value, *, prefix: str = "") -> torch.Tensor:
        """``value`` as a float tensor (default dtype), or ``ValueError`` naming the field
        (``prefix + name``), the first bad value and the range.

        Examples:
            >>> ParamSpec("mass", 1.0, unit="kg").check(-2.0)
            Traceback (most recent call last):
            ...
            ValueError: mass must be finite and > 0 kg, got -2.0
        """
        name = prefix + self.name
        t = as_float_tensor(value, name=name)
        ok = self.contains(t)
        if not bool(ok.all()):
            bad = t[~ok].flatten()[0].item() if t.ndim else t.item()
            unit = f" {self.unit}" if self.unit else ""
            raise ValueError(f"{name} must be finite and {self.range_text}{unit}, got {bad}")
        return t


def param(default: float, *, unit: str = "", low: float | None = 0.0, low_open: bool = True,
          high: float | None = None, high_open: bool = False, varies: bool = False,
          certificate: bool = False, help: str = ""):
    """A :class:`PlantParams` field with its physical declaration.

    Args:
        default (float): the nominal value.

    Keyword Args:
        unit (str): SI unit, for messages and docs (``"kg"``, ``"s"``).
        low (float, optional): lower end of the physical range (``None``: unbounded).
            Defaults to 0.
        low_open (bool): the range excludes ``low`` (``> low``). Defaults to ``True``: a
            parameter is positive unless declared otherwise (``low_open=False``: ``>= 0``,
            e.g. a noise std).
        high (float, optional): upper end (``None``: unbounded).
        high_open (bool): the range excludes ``high``. Defaults to ``False``.
        varies (bool): a mismatch distribution may draw it (the deployed plant's value differs
            from the model's). Defaults to ``False`` (e.g. ``dt``, ``gravity``).
        certificate (bool): the analytic certificate's terms (error dynamics, Lipschitz
            constant) are computed from it: a deployment drawing another value changes them.
        help (str): one line for docs.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class P(PlantParams):
        ...     mass: float = param(1.0, unit="kg", varies=True)
        ...     noise_std: float = param(0.0, unit="m/s", low_open=False)
        >>> P(mass=2.0).mass
        tensor(2.)
        >>> P(noise_std=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: noise_std must be finite and >= 0 m/s, got -1.0
        >>> [s.name for s in P.declared().values() if s.varies]
        ['mass']
    """
    if not (isinstance(default, (int, float)) and not isinstance(default, bool)
            and math.isfinite(default)):
        raise ValueError(f"param default must be a finite number, got {default!r}")
    spec = dict(default=float(default), unit=unit, low=low, low_open=low_open, high=high,
                high_open=high_open, varies=varies, certificate=certificate, help=help)
    return field(default=float(default), metadata={_KEY: spec})


@dataclass
class PlantParams:
    """A plant's parameters: each field a float or a tensor broadcastable to the batch shape,
    stored as a float tensor and validated against its :func:`param` declaration. A field
    declared without :func:`param` must be finite and > 0 (declare it with
    ``param(default, low_open=False)`` to allow 0). Subclasses only declare their fields."""

    def __post_init__(self):
        specs = self.declared()
        for f in fields(self):
            setattr(self, f.name, specs[f.name].check(getattr(self, f.name)))

    @classmethod
    def declared(cls) -> dict[str, ParamSpec]:
        """Every field's declaration, name -> :class:`ParamSpec`, in field order (a field
        without :func:`param`: positive, not varying)."""
        out = {}
        for f in fields(cls):
            meta = f.metadata.get(_KEY)
            if meta is None:
                default = f.default if isinstance(f.default, (int, float)) else math.nan
                out[f.name] = ParamSpec(f.name, float(default))
            else:
                out[f.name] = ParamSpec(f.name, **meta)
        return out

    def to(self, device):
        """A copy with every field on ``device``."""
        return type(self)(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    def replace(self, **values) -> PlantParams:
        """A validated copy with some fields replaced (``ValueError`` for an unknown name)."""
        names = [f.name for f in fields(self)]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ValueError(f"{type(self).__name__} has no parameter {unknown[0]!r} (it has "
                             f"{', '.join(names)})")
        return type(self)(**{n: values.get(n, getattr(self, n)) for n in names})
