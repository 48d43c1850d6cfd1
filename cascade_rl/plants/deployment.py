"""The deployed plant: what differs between the model a controller is designed from and the
plant it runs on (``docs/new_plant.md``, "Deployment").

A :class:`Deployment` is handed to :meth:`~cascade_rl.plants.CascadePlant.closed_loop_env`: the
inner loop's law is built from the nominal parameters (``plant.params(env_cfg)``), the physics
steps :attr:`Deployment.params`, and the plant-neutral transforms
:class:`~cascade_rl.transforms.ActuatorLag`, :class:`~cascade_rl.transforms.MeasurementDelay`
and :class:`~cascade_rl.transforms.MeasurementNoise` are inserted where the deployment asks for
them. ``Deployment()`` (and ``deployment=None``) is the nominal plant.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from cascade_rl.plants.params import PlantParams
from cascade_rl.validation import as_float_tensor

__all__ = ["Deployment"]

Tensor = torch.Tensor


def _check_lag_or_noise(name: str, value) -> Tensor:
    t = as_float_tensor(value, name=name)
    ok = torch.isfinite(t) & (t >= 0)
    if not bool(ok.all()):
        bad = t[~ok].flatten()[0].item() if t.ndim else t.item()
        raise ValueError(f"Deployment.{name} must be finite and >= 0, got {bad}")
    return t


def _check_delay(value) -> Tensor:
    if isinstance(value, (str, bytes, bool)) or value is None:
        raise ValueError(f"Deployment.measurement_delay must be a whole number of steps (an int "
                         f"or an int64 tensor), got {type(value).__name__} {value!r}")
    t = torch.as_tensor(value)
    if t.is_complex() or t.dtype == torch.bool:
        raise ValueError(f"Deployment.measurement_delay must be a whole number of steps, got "
                         f"{t.dtype}")
    if t.is_floating_point():
        bad = ~torch.isfinite(t) | (t != torch.round(t))
        if bool(bad.any()):
            v = t[bad].flatten()[0].item() if t.ndim else t.item()
            raise ValueError(f"Deployment.measurement_delay must be a whole number of steps, "
                             f"got {v}")
    t = t.to(torch.int64)
    if bool((t < 0).any()):
        v = t[t < 0].flatten()[0].item() if t.ndim else t.item()
        raise ValueError(f"Deployment.measurement_delay must be >= 0 steps, got {v}")
    return t


@dataclass(frozen=True)
class Deployment:
    """What differs between the model the controller is designed from and the plant it runs
    on, per env (every tensor broadcastable to the env batch ``[*B]``).

    Args:
        params (PlantParams, optional): the true plant's parameters (fields ``[*B]`` or
            scalars; validated by their declarations). ``None``: the nominal ones.
        actuator_lag (float or Tensor): time constant in s (>= 0) of a first-order lag on the
            plant input the inner loop drives (``physics.control_index``); 0: none.
        measurement_delay (int or Tensor): whole steps (int64, >= 0) by which the inner loop's
            measurement of the inner state lags it; 0: none.
        measurement_noise (float or Tensor): std (>= 0, in the inner state's units) of Gaussian
            noise on the inner state the inner loop reads, ``[*B]`` or ``[*B, inner_dim]``;
            0: none.

    Examples:
        >>> Deployment().changes_loop
        False
        >>> Deployment(actuator_lag=0.02).loop_changes()
        ('actuator_lag',)
        >>> Deployment(measurement_delay=1.5)
        Traceback (most recent call last):
        ...
        ValueError: Deployment.measurement_delay must be a whole number of steps, got 1.5
    """

    params: PlantParams | None = None
    actuator_lag: float | Tensor = 0.0
    measurement_delay: int | Tensor = 0
    measurement_noise: float | Tensor = 0.0

    def __post_init__(self):
        if self.params is not None and not isinstance(self.params, PlantParams):
            raise ValueError(f"Deployment.params must be a PlantParams (or None), got "
                             f"{type(self.params).__name__}")
        object.__setattr__(self, "actuator_lag",
                           _check_lag_or_noise("actuator_lag", self.actuator_lag))
        object.__setattr__(self, "measurement_noise",
                           _check_lag_or_noise("measurement_noise", self.measurement_noise))
        object.__setattr__(self, "measurement_delay", _check_delay(self.measurement_delay))

    # ------------------------------------------------------------------------- queries
    @property
    def has_lag(self) -> bool:
        return bool((self.actuator_lag > 0).any())

    @property
    def has_delay(self) -> bool:
        return bool((self.measurement_delay > 0).any())

    @property
    def has_noise(self) -> bool:
        return bool((self.measurement_noise > 0).any())

    def drawn(self, nominal: PlantParams | None = None) -> tuple[str, ...]:
        """The parameters whose deployed value differs from ``nominal`` somewhere (default:
        the params class's declared defaults), in field order."""
        if self.params is None:
            return ()
        nominal = type(self.params)() if nominal is None else nominal
        out = []
        for f in fields(self.params):
            true, nom = getattr(self.params, f.name), getattr(nominal, f.name)
            if not bool(torch.eq(true, nom.to(true.device)).all()):
                out.append(f.name)
        return tuple(out)

    def loop_changes(self, nominal: PlantParams | None = None) -> tuple[str, ...]:
        """Why the analytic certificate's terms (computed from ``nominal``: the error dynamics
        of the nominal inner loop, the Lipschitz constant) do not hold for this deployment:
        ``"actuator_lag"``, ``"measurement_delay"``, ``"measurement_noise"``, and
        ``"params.<name>"`` for each drawn parameter declared ``certificate=True``; ``()``
        when they hold (then the nominal certificate applies)."""
        reasons = [n for n, on in (("actuator_lag", self.has_lag),
                                   ("measurement_delay", self.has_delay),
                                   ("measurement_noise", self.has_noise)) if on]
        if self.params is not None:
            specs = type(self.params).declared()
            reasons += [f"params.{n}" for n in self.drawn(nominal) if specs[n].certificate]
        return tuple(reasons)

    @property
    def changes_loop(self) -> bool:
        """Whether the analytic (Theorem-1) terms computed from the nominal model would be
        wrong for this deployment (:meth:`loop_changes` against the declared defaults; use
        ``loop_changes(plant.params(env_cfg))`` where the nominal is a config's)."""
        return bool(self.loop_changes())

    @property
    def is_nominal(self) -> bool:
        """No lag, delay, noise or parameter of its own: the nominal closed loop exactly."""
        return self.params is None and not (self.has_lag or self.has_delay or self.has_noise)
