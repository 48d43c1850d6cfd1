"""The base of inner-loop laws: named, validated, per-env gains kept as buffers."""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import nn

from cascade_rl.validation import check_positive

__all__ = ["InnerLoopController"]


class InnerLoopController(nn.Module):
    """An inner-loop law ``u = K(r, x, ...)`` whose gains are named buffers.

    Subclasses list their gains in ``gain_names`` (and the ones that may be 0 in
    ``nonnegative_gains``); each gain is a scalar or a per-env tensor ``[*B]``, so a whole gain
    grid runs as one batch. Gains are read as ``controller.gains`` (a dict name -> tensor) and
    changed, validated, with ``controller.set_gains(name=value, ...)``.

    A law may carry a state of its own (an integrator): it then sets ``state_size`` > 0 and
    ``forward`` takes the previous state after the inner state and returns ``(u, state)``.
    """

    #: names of the gains, in the order of the gain grid's axes
    gain_names: tuple[str, ...] = ()
    #: gains that may be 0 (the others must be > 0)
    nonnegative_gains: tuple[str, ...] = ()
    #: size of the controller's carried state (0: stateless)
    state_size: int = 0
    #: the tensordict entries ``forward`` reads after the inner state (and its own state), in
    #: order: the inner loop's ``controller_keys`` (e.g. ``("reference_rate_estimate",)``)
    inputs: tuple[str, ...] = ()
    #: the inner-state entries it tracks (the inner loop's ``tracked_index``)
    tracked_index: tuple[int, ...] = (0,)

    def __init__(self, **gains):
        super().__init__()
        if set(gains) != set(self.gain_names):
            raise ValueError(f"{type(self).__name__} takes the gains {list(self.gain_names)}, "
                             f"got {sorted(gains)}")
        checked = {name: self._check(name, gains[name]) for name in self.gain_names}
        self._check_together(checked)
        for name in self.gain_names:
            self.register_buffer(name, checked[name])

    def _check(self, name: str, value) -> torch.Tensor:
        return check_positive(name, value, allow_zero=name in self.nonnegative_gains)

    def _check_together(self, gains: dict[str, torch.Tensor]) -> None:
        """Checks of the gains as a set (e.g. derived gains that must stay finite); raises
        ``ValueError``. Nothing by default."""

    @property
    def gains(self) -> dict[str, torch.Tensor]:
        """The gains, name -> tensor (scalar or ``[*B]``)."""
        return {name: getattr(self, name) for name in self.gain_names}

    def set_gains(self, gains: Mapping | None = None, /, **kwargs) -> None:
        """Replaces some or all gains (each validated; the device is kept).

        Raises:
            ValueError: an unknown gain name, or a value out of range.
        """
        gains = {**(gains or {}), **kwargs}
        unknown = sorted(set(gains) - set(self.gain_names))
        if unknown:
            raise ValueError(f"unknown gain(s) {unknown} for {type(self).__name__}: allowed "
                             f"{list(self.gain_names)}")
        checked = {k: self._check(k, v) for k, v in gains.items()}  # all or nothing
        self._check_together({**self.gains, **checked})
        for name, value in checked.items():
            setattr(self, name, value.to(getattr(self, name).device))

    def column(self, name: str) -> torch.Tensor:
        """Gain ``name`` broadcastable to ``[*B, 1]``."""
        g = getattr(self, name)
        return g.unsqueeze(-1) if g.ndim else g
