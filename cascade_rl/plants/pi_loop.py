"""The exact error model of a PI inner loop on a first-order inner state.

For an inner state ``x`` with ``x_{t+1} = a x_t + b u_t`` (plus terms a feed-forward cancels,
e.g. a DC motor's back-EMF) under the PI law of :class:`~cascade_rl.transforms.PIController`
(``e_t = r_t - x_t``, ``q_t = q_{t-1} + dt e_t``, ``u_t = k_p e_t + k_i q_t``) and the error
state ``xi_t = [x_t - r_t, k_i q_{t-1} - c r_t]`` with ``c = (1 - a) / b`` (the command that
holds ``x = r``, per unit of ``r``)::

    xi_{t+1} = A xi_t + B (r_{t+1} - r_t),   A = [[a - b (k_p + k_i dt), b],   B = [-1, -c]
                                                  [-k_i dt,             1]],

exactly (no saturation). The motor cart's force lag, the example DC motor's current and the
tests' one-way pump are such loops (``docs/new_plant.md``, "Conventions").
"""

from __future__ import annotations

import torch

__all__ = ["pi_error_dynamics", "pi_error_state"]


def pi_error_dynamics(k_p, k_i, dt: float, a: float, b: float, c: float):
    """``(A [*G, 2, 2], B [*G, 2])`` (float64) of the module's model, gains of any shape.

    Examples:
        >>> A, B = pi_error_dynamics(1.0, 8.0, dt=0.05, a=0.5, b=0.5, c=1.0)
        >>> A.round(decimals=6).tolist(), B.tolist()
        ([[-0.2, 0.5], [-0.4, 1.0]], [-1.0, -1.0])
    """
    kp, ki = torch.broadcast_tensors(torch.as_tensor(k_p, dtype=torch.float64),
                                     torch.as_tensor(k_i, dtype=torch.float64))
    row0 = torch.stack([a - b * (kp + ki * dt), torch.full_like(kp, b)], -1)
    row1 = torch.stack([-ki * dt, torch.ones_like(kp)], -1)
    B = torch.stack([-torch.ones_like(kp), torch.full_like(kp, -c)], -1)
    return torch.stack([row0, row1], -2), B


def pi_error_state(td, env, gains, c: float = 1.0, index: int = 0) -> torch.Tensor:
    """``xi_t = [x_t - r_t, k_i q_{t-1} - c r_t]`` ``[*B, 2]`` (float64) from step ``t``'s
    closed-loop tensordict: ``x_t`` the root's ``"inner_state"`` (pre-step), ``q_{t-1}`` its
    ``"controller_state"``, ``r_t`` the action's entry ``index`` clipped to the env's bounds;
    ``k_i`` the gain named ``"k_i"`` (``gains`` ``[G]`` for a ``[G, N]`` batch; ``None``: the
    env's own)."""
    space = env.action_spec.space
    ref = torch.clamp(td.get("action")[..., index], space.low[..., index],
                      space.high[..., index])
    if gains is None:  # the env's own PI loop, [*B] or scalar
        k_i = env.inner_loop.gains["k_i"].to(ref.dtype)
    else:
        k_i = torch.as_tensor(gains["k_i"], dtype=ref.dtype, device=ref.device)
        k_i = k_i.reshape(*k_i.shape, *([1] * (ref.ndim - k_i.ndim)))
    q_prev = td.get("controller_state")[..., 0]
    x = td.get("inner_state")[..., 0]
    return torch.stack([x - ref, k_i * q_prev - c * ref], -1).double()
