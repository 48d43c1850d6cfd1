"""The closed-loop full-order quadrotor: ``FullQuadrotorEnv`` + reference-rate filter + PD loop."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchrl.envs import Compose, TransformedEnv

from cascade_rl.envs.quadrotor import FullQuadrotorEnv, ReducedQuadrotorEnv
from cascade_rl.plants.quadrotor import QuadrotorParams, QuadrotorTask
from cascade_rl.transforms import PDInnerLoop, ReferenceRateFilter

__all__ = ["make_closed_loop_env"]


def make_closed_loop_env(
    batch_size: int | Sequence[int] = 1,
    omega_n: float | torch.Tensor = 6.0,
    zeta: float | torch.Tensor = 0.7,
    *,
    device: torch.device | str = "cpu",
    params: QuadrotorParams | None = None,
    task: QuadrotorTask | None = None,
    max_steps: int = 200,
    dF_max: float = 5.0,
    theta_max: float = 0.5,
    moment_max: float = 10.0,
    time_constant: float = 0.1,
    reset_mode: str = "hold",
    cost_margin: float = 0.0,
    seed: int | None = None,
) -> TransformedEnv:
    """Build the closed-loop full-order env whose action spec is the reduced env's ``[dF, theta*]``.

    ``TransformedEnv(FullQuadrotorEnv, Compose(PDInnerLoop, ReferenceRateFilter))``: on each step
    the filter estimates ``theta*``'s rate, the PD loop computes ``M`` and ``F = m g + dF``, and
    the plant steps. A policy built for :class:`ReducedQuadrotorEnv` runs on it unchanged.

    Args:
        batch_size (int or sequence of int): batch shape ``B``. Defaults to 1.
        omega_n (float or Tensor): natural frequency in rad/s, scalar or ``[*B]``. Defaults to 6.
        zeta (float or Tensor): damping ratio, scalar or ``[*B]``. Defaults to 0.7.

    Keyword Args:
        device, params, task, max_steps, dF_max, moment_max, cost_margin, seed: see
            :class:`~cascade_rl.envs.FullQuadrotorEnv`.
        theta_max (float): bound of the pitch reference in rad. Defaults to 0.5.
        time_constant (float): reference-rate filter ``T_f`` in s. Defaults to 0.1.
        reset_mode (str): filter reset convention, ``"hold"`` or ``"zero"``. Defaults to ``"hold"``.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = make_closed_loop_env(4, omega_n=torch.tensor([2.0, 4, 6, 8]), zeta=0.5, seed=0)
        >>> check_env_specs(env)
        >>> env.rollout(5)["next", "tracking_error"].shape
        torch.Size([4, 5, 1])
    """
    params = params or QuadrotorParams()
    base = FullQuadrotorEnv(
        batch_size=batch_size,
        device=device,
        params=params,
        task=task,
        max_steps=max_steps,
        dF_max=dF_max,
        moment_max=moment_max,
        cost_margin=cost_margin,
        seed=seed,
    )
    for name, value in (("omega_n", omega_n), ("zeta", zeta)):
        shape = torch.as_tensor(value).shape
        try:
            ok = torch.broadcast_shapes(shape, base.batch_size) == base.batch_size
        except RuntimeError:
            ok = False
        if not ok:
            raise ValueError(
                f"{name} of shape {tuple(shape)} does not broadcast to the batch shape "
                f"{tuple(base.batch_size)}"
            )
    reduced_spec = ReducedQuadrotorEnv.reduced_action_spec(
        base.batch_size, dF_max, theta_max, base.device
    )
    inner = PDInnerLoop(
        torch.as_tensor(omega_n, device=base.device),
        torch.as_tensor(zeta, device=base.device),
        reduced_spec,
        inertia=float(params.inertia),
        feedthrough_offset=float(params.hover_thrust),
    ).to(base.device)
    rate = ReferenceRateFilter(
        inner.reference_index,
        dt=float(params.dt),
        time_constant=time_constant,
        reset_mode=reset_mode,
    )
    return TransformedEnv(base, Compose(inner, rate))
