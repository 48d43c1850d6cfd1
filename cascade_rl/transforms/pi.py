"""A PI law with its integrator in the tensordict, for :class:`~cascade_rl.transforms.InnerLoop`.

:class:`PIController` is a stateful controller (``state_size`` > 0): the inner loop keeps its
integrator per env in the tensordict, resets it with the env and carries it across steps.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchrl.data import TensorSpec

from cascade_rl.transforms.controller import InnerLoopController
from cascade_rl.transforms.inner_loop import InnerLoop
from cascade_rl.validation import check_positive

__all__ = ["PIController", "PIInnerLoop"]


class PIController(InnerLoopController):
    r"""PI law on the tracking error with a backward-Euler integrator.

    With ``e_t = r_t - x_t`` (``x = inner_state[..., tracked_index]``)::

        q_t = q_{t-1} + dt e_t          u_t = k_ff r_t + k_p e_t + k_i q_t

    ``q`` (``[*B, n]``, units of ``x`` times s) is the controller's state: the inner loop passes
    ``q_{t-1}`` and stores the returned ``q_t``. ``k_ff`` is a feed-forward of the reference
    (0 by default: the textbook PI law, whose integrator alone removes the steady-state error).

    Args:
        k_p (float or Tensor): proportional gain (u per unit of x), >= 0, scalar or ``[*B]``.
        k_i (float or Tensor): integral gain in 1/s, >= 0, scalar or ``[*B]``.

    Keyword Args:
        dt (float): sampling time in s.
        tracked_index (sequence of int): inner-state entries that track the references.
        feedforward (float): ``k_ff``. Defaults to 0.

    ``forward(reference [*B, n], inner_state [*B, m], q_prev [*B, n]) -> (u [*B, n], q [*B, n])``.

    Examples:
        >>> pi = PIController(2.0, 10.0, dt=0.05, tracked_index=[0])
        >>> u, q = pi(torch.tensor([[1.0]]), torch.zeros(1, 1), torch.zeros(1, 1))
        >>> round(u.item(), 4), round(q.item(), 4)  # 2 * 1 + 10 * 0.05
        (2.5, 0.05)
    """

    gain_names = ("k_p", "k_i")
    nonnegative_gains = ("k_p", "k_i")

    def __init__(
        self,
        k_p: float | torch.Tensor,
        k_i: float | torch.Tensor,
        *,
        dt: float,
        tracked_index: Sequence[int],
        feedforward: float = 0.0,
    ):
        super().__init__(k_p=k_p, k_i=k_i)
        self.dt = float(check_positive("dt", dt))
        self.feedforward = float(check_positive("feedforward", feedforward, allow_zero=True))
        self.tracked_index = tuple(int(i) for i in tracked_index)
        if not self.tracked_index:
            raise ValueError("tracked_index must name at least one inner-state entry")
        self.state_size = len(self.tracked_index)
        self._tracked = list(self.tracked_index)

    def forward(
        self, reference: torch.Tensor, inner_state: torch.Tensor, q_prev: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        kp, ki = self.column("k_p"), self.column("k_i")
        error = reference - inner_state[..., self._tracked]
        q = q_prev + self.dt * error
        return self.feedforward * reference + kp * error + ki * q, q


class PIInnerLoop(InnerLoop):
    """:class:`~cascade_rl.transforms.InnerLoop` with :class:`PIController`.

    The integrator lives under ``"controller_state"``. Layout and plant numbers are arguments
    (e.g. :func:`cascade_rl.plants.motor_cart.make_closed_loop_env` supplies the cart's).

    Args:
        k_p (float or Tensor): proportional gain, scalar or ``[*B]``.
        k_i (float or Tensor): integral gain in 1/s, scalar or ``[*B]``.
        action_spec (Bounded): the reduced action spec.

    Keyword Args:
        dt (float): sampling time in s.
        reference_index, control_index, tracked_index: see :class:`InnerLoop`.
        feedforward (float): reference feed-forward ``k_ff``. Defaults to 0.
        **kwargs: forwarded to :class:`InnerLoop`.
    """

    def __init__(
        self,
        k_p: float | torch.Tensor,
        k_i: float | torch.Tensor,
        action_spec: TensorSpec,
        *,
        dt: float,
        reference_index: Sequence[int],
        control_index: Sequence[int],
        tracked_index: Sequence[int],
        feedforward: float = 0.0,
        **kwargs,
    ):
        controller = PIController(
            k_p, k_i, dt=dt, tracked_index=tracked_index, feedforward=feedforward
        )
        super().__init__(
            controller,
            action_spec,
            reference_index=reference_index,
            control_index=control_index,
            tracked_index=tracked_index,
            **kwargs,
        )
