"""The PD law of a second-order inner loop and its :class:`InnerLoop` (``docs/spec.md`` §3)."""

from __future__ import annotations

import contextlib
from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey
from torchrl.data import TensorSpec

from cascade_rl.transforms.controller import InnerLoopController
from cascade_rl.transforms.inner_loop import InnerLoop, as_slice, take
from cascade_rl.validation import check_positive

__all__ = ["PDController", "PDInnerLoop"]


class PDController(InnerLoopController):
    r"""PD law ``u = -K_p (x - r) - K_d (x_dot - r_dot)``, ``K_p = J ω_n²``, ``K_d = 2 J ζ ω_n``.

    For an inner plant ``x_ddot = u / J`` this places the closed-loop poles at natural frequency
    ``ω_n`` and damping ``ζ``.

    Args:
        omega_n (float or Tensor): natural frequency in rad/s (> 0), scalar or per env ``[*B]``.
        zeta (float or Tensor): damping ratio (>= 0), scalar or ``[*B]``.

    Keyword Args:
        inertia (float or Tensor): J, the gain of ``x_ddot = u / J`` (e.g. kg·m² for a pitch).
        position_index (sequence of int): entries of the inner state that track the references.
        rate_index (sequence of int): entries holding their rates.

    ``forward(reference [*B, n], inner_state [*B, m], reference_rate [*B, n]) -> u [*B, n]``.

    Examples:
        >>> pd = PDController(6.0, 0.5, inertia=0.02, position_index=[0], rate_index=[1])
        >>> u = pd(torch.tensor([[0.1]]), torch.zeros(1, 2), torch.zeros(1, 1))
        >>> round(u.item(), 4)  # K_p * 0.1 = 0.02 * 36 * 0.1
        0.072
        >>> pd.set_gains(omega_n=3.0); float(pd.gains["omega_n"])
        3.0
    """

    gain_names = ("omega_n", "zeta")
    nonnegative_gains = ("zeta",)
    inputs = ("reference_rate_estimate",)

    def __init__(
        self,
        omega_n: float | torch.Tensor,
        zeta: float | torch.Tensor,
        *,
        inertia: float | torch.Tensor,
        position_index: Sequence[int],
        rate_index: Sequence[int],
    ):
        super().__init__(omega_n=omega_n, zeta=zeta)
        self.register_buffer("inertia", check_positive("inertia", inertia))
        if len(position_index) != len(rate_index) or not position_index:
            raise ValueError(
                f"position_index {list(position_index)} and rate_index {list(rate_index)} "
                "must be non-empty and of the same length"
            )
        self.position_index, self.rate_index = list(position_index), list(rate_index)
        self.tracked_index = tuple(self.position_index)
        self.register_buffer("_pos_idx", torch.tensor(self.position_index), persistent=False)
        self.register_buffer("_rate_idx", torch.tensor(self.rate_index), persistent=False)
        self._pos_sl, self._rate_sl = as_slice(self.position_index), as_slice(self.rate_index)
        self._gain_cache: tuple | None = None

    def _check_together(self, gains: dict[str, torch.Tensor]) -> None:
        inertia = getattr(self, "inertia", None)
        j = torch.as_tensor(1.0) if inertia is None else inertia
        wn, zeta = gains["omega_n"], gains["zeta"]
        for name, k in (("K_p", j * wn**2), ("K_d", 2 * j * zeta * wn)):
            if not bool(torch.isfinite(k).all()):
                raise ValueError(f"omega_n={float(wn.max()):g}, zeta={float(zeta.max()):g} give "
                                 f"a non-finite gain {name} = J omega_n^2 (float32): lower them")

    def forward(
        self, reference: torch.Tensor, inner_state: torch.Tensor, reference_rate: torch.Tensor
    ) -> torch.Tensor:
        kp, kd = self._pd_gains()
        x = take(inner_state, self._pos_sl, self._pos_idx)
        x_dot = take(inner_state, self._rate_sl, self._rate_idx)
        return -kp * (x - reference) - kd * (x_dot - reference_rate)


    def _pd_gains(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``K_p = J ω_n²``, ``K_d = 2 J ζ ω_n`` (broadcastable to ``[*B, 1]``), computed again
        only when a gain tensor is replaced or changed in place (or autograd tracks one)."""
        if torch.compiler.is_compiling():  # traced: no cache (the graph computes them)
            wn, zeta, j = self.column("omega_n"), self.column("zeta"), self.inertia
            return j * wn**2, 2 * j * zeta * wn
        tensors = (self.omega_n, self.zeta, self.inertia)
        try:
            key = tuple(t._version for t in tensors)
        except RuntimeError:  # inference tensors carry no version counter: no cache
            key = None
        cache = self._gain_cache
        if (key is not None and cache is not None and cache[1] == key
                and all(a is b for a, b in zip(cache[0], tensors))):
            return cache[2]
        cacheable = key is not None and not any(t.requires_grad for t in tensors)
        # normal tensors even under inference_mode, so a cached gain may be used outside it
        with torch.inference_mode(False) if cacheable else contextlib.nullcontext():
            wn, zeta, j = self.column("omega_n"), self.column("zeta"), self.inertia
            gains = (j * wn**2, 2 * j * zeta * wn)
        self._gain_cache = (tensors, key, gains) if cacheable else None
        return gains


class PDInnerLoop(InnerLoop):
    """:class:`InnerLoop` with :class:`PDController`, reading a filtered reference rate.

    Every layout and plant number is an argument (a plant's factory supplies them, e.g.
    :func:`cascade_rl.plants.quadrotor.make_closed_loop_env`).

    Args:
        omega_n (float or Tensor): natural frequency in rad/s, scalar or ``[*B]``.
        zeta (float or Tensor): damping ratio, scalar or ``[*B]``.
        action_spec (Bounded): the reduced action spec.

    Keyword Args:
        inertia (float): J of ``x_ddot = u / J``.
        reference_index, control_index, tracked_index, feedthrough_offset: see
            :class:`InnerLoop`.
        rate_index (sequence of int): inner-state entries of the tracked entries' rates.
        rate_key (NestedKey): the filter's per-step estimate. Defaults to
            ``"reference_rate_estimate"``.
        **kwargs: forwarded to :class:`InnerLoop`.

    The gains change after construction with ``loop.set_gains(omega_n=..., zeta=...)``.
    """

    def __init__(
        self,
        omega_n: float | torch.Tensor,
        zeta: float | torch.Tensor,
        action_spec: TensorSpec,
        *,
        inertia: float,
        reference_index: Sequence[int],
        control_index: Sequence[int],
        tracked_index: Sequence[int],
        rate_index: Sequence[int],
        feedthrough_offset: float | torch.Tensor = 0.0,
        rate_key: NestedKey = "reference_rate_estimate",
        **kwargs,
    ):
        controller = PDController(
            omega_n, zeta, inertia=inertia, position_index=tracked_index, rate_index=rate_index
        )
        super().__init__(
            controller,
            action_spec,
            reference_index=reference_index,
            control_index=control_index,
            tracked_index=tracked_index,
            feedthrough_offset=feedthrough_offset,
            controller_keys=[rate_key],
            **kwargs,
        )
