"""A PI law with its integrator in the tensordict, for :class:`~cascade_rl.transforms.InnerLoop`.

:class:`PIController` is a stateful controller (``state_size`` > 0): the inner loop keeps its
integrator per env in the tensordict, resets it with the env and carries it across steps.
:class:`PIInnerLoop` is :class:`~cascade_rl.transforms.InnerLoop` with it, in the motor cart's
layout by default (reduced action ``[f*]``, plant action ``[u]``, inner state ``[f]``).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchrl.data import TensorSpec

from cascade_rl.transforms.inner_loop import InnerLoop
from cascade_rl.validation import check_positive

__all__ = ["PIController", "PIInnerLoop"]


class PIController(nn.Module):
    r"""PI law on the tracking error with a backward-Euler integrator.

    With ``e_t = r_t - x_t`` (``x = inner_state[..., tracked_index]``)::

        q_t = q_{t-1} + dt e_t          u_t = k_ff r_t + k_p e_t + k_i q_t

    ``q`` (``[*B, n]``, units of ``x`` times s) is the controller's state: the inner loop passes
    ``q_{t-1}`` and stores the returned ``q_t``. ``k_ff`` is a feed-forward of the reference
    (0 by default: the textbook PI law, whose integrator alone removes the steady-state error).

    Args:
        k_p (float or Tensor): proportional gain (dimensionless: u and x share units), >= 0,
            scalar or per env ``[*B]``.
        k_i (float or Tensor): integral gain in 1/s, >= 0, scalar or ``[*B]``.

    Keyword Args:
        dt (float): sampling time in s. Defaults to 0.05.
        tracked_index (sequence of int): inner-state entries that track the references.
            Defaults to ``(0,)``.
        feedforward (float): ``k_ff``. Defaults to 0.

    ``forward(reference [*B, n], inner_state [*B, m], q_prev [*B, n]) -> (u [*B, n], q [*B, n])``.
    The gains are buffers; assign ``k_p``/``k_i`` (validated) to change them, e.g. for a sweep.

    Examples:
        >>> pi = PIController(2.0, 10.0)
        >>> u, q = pi(torch.tensor([[1.0]]), torch.zeros(1, 1), torch.zeros(1, 1))
        >>> round(u.item(), 4), round(q.item(), 4)  # 2 * 1 + 10 * 0.05
        (2.5, 0.05)
    """

    def __init__(
        self,
        k_p: float | torch.Tensor,
        k_i: float | torch.Tensor,
        *,
        dt: float = 0.05,
        tracked_index: Sequence[int] = (0,),
        feedforward: float = 0.0,
    ):
        super().__init__()
        self.register_buffer("_k_p", check_positive("k_p", k_p, allow_zero=True))
        self.register_buffer("_k_i", check_positive("k_i", k_i, allow_zero=True))
        self.dt = float(check_positive("dt", dt))
        self.feedforward = float(check_positive("feedforward", feedforward, allow_zero=True))
        self.tracked_index = [int(i) for i in tracked_index]
        if not self.tracked_index:
            raise ValueError("tracked_index must name at least one inner-state entry")
        self.state_size = len(self.tracked_index)

    @property
    def k_p(self) -> torch.Tensor:
        return self._k_p

    @k_p.setter
    def k_p(self, value) -> None:
        self._k_p = check_positive("k_p", value, allow_zero=True).to(self._k_p.device)

    @property
    def k_i(self) -> torch.Tensor:
        return self._k_i

    @k_i.setter
    def k_i(self, value) -> None:
        self._k_i = check_positive("k_i", value, allow_zero=True).to(self._k_i.device)

    def gains(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(k_p, k_i)``, each broadcastable to ``[*B, 1]``."""
        kp, ki = self._k_p, self._k_i
        return (kp.unsqueeze(-1) if kp.ndim else kp), (ki.unsqueeze(-1) if ki.ndim else ki)

    def forward(
        self, reference: torch.Tensor, inner_state: torch.Tensor, q_prev: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        kp, ki = self.gains()
        error = reference - inner_state[..., self.tracked_index]
        q = q_prev + self.dt * error
        return self.feedforward * reference + kp * error + ki * q, q


class PIInnerLoop(InnerLoop):
    """:class:`~cascade_rl.transforms.InnerLoop` with :class:`PIController`.

    Defaults are the motor cart's layout: reduced action ``[f*]`` (the force reference), plant
    action ``[u]`` (the motor command), inner state ``[f]`` (the motor force), no feed-through.
    The integrator lives under ``"controller_state"``.

    Args:
        k_p (float or Tensor): proportional gain, scalar or ``[*B]``.
        k_i (float or Tensor): integral gain in 1/s, scalar or ``[*B]``.
        action_spec (Bounded): the reduced action spec.

    Keyword Args:
        dt (float): sampling time in s. Defaults to 0.05.
        feedforward (float): reference feed-forward ``k_ff``. Defaults to 0.
        reference_index, control_index, tracked_index: see :class:`InnerLoop`; defaults
            ``(0,)`` each.
        **kwargs: forwarded to :class:`InnerLoop`.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl.envs.utils import check_env_specs
        >>> from cascade_rl.envs import FullMotorCartEnv, ReducedMotorCartEnv
        >>> base = FullMotorCartEnv(batch_size=[3], seed=0)
        >>> spec = ReducedMotorCartEnv.reduced_action_spec(base.batch_size)
        >>> env = TransformedEnv(base, PIInnerLoop(1.0, torch.tensor([2.0, 4.0, 8.0]), spec))
        >>> check_env_specs(env)
        >>> env.rollout(4)["next", "controller_state"].shape
        torch.Size([3, 4, 1])
    """

    def __init__(
        self,
        k_p: float | torch.Tensor,
        k_i: float | torch.Tensor,
        action_spec: TensorSpec,
        *,
        dt: float = 0.05,
        feedforward: float = 0.0,
        reference_index: Sequence[int] = (0,),
        control_index: Sequence[int] = (0,),
        tracked_index: Sequence[int] = (0,),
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

    @property
    def k_p(self) -> torch.Tensor:
        return self.controller.k_p

    @k_p.setter
    def k_p(self, value) -> None:
        self.controller.k_p = value

    @property
    def k_i(self) -> torch.Tensor:
        return self.controller.k_i

    @k_i.setter
    def k_i(self, value) -> None:
        self.controller.k_i = value
