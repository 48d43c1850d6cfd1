"""Motor-driven cart physics: the one copy the cart's envs, transforms and tests call.

A cart of mass ``m`` on a rail, pushed by a motor whose force lags its command with a first-order
time constant ``tau``. Full-order state: outer ``[x, v]`` (m, m/s) and inner ``[f]`` (N, the motor
force); input: the motor command ``u`` (N)::

    m x_ddot = f          tau f_dot = u - f

Discretisation (``dt`` = 0.05 s): the outer update is semi-implicit Euler (velocity first with the
force at the *current* step, then position with the new velocity); the lag is discretised exactly
for a command held over the step (zero-order hold, ``a_m = exp(-dt/tau)``)::

    v_{t+1} = v_t + (f_t/m) dt (+ noise)      x_{t+1} = x_t + v_{t+1} dt
    f_{t+1} = a_m f_t + (1 - a_m) u_t

The outer update takes the force as an argument, so the reduced-order model (the force reference
``f*`` as the input) and the full-order model (the state's force ``f``) share one function: with
``f_t = f*_t`` the two outer transitions are bit-identical (paper Assumption 2). The inner update
depends on ``(f, u)`` only (Assumption 1). See ``docs/motor_cart.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from cascade_rl.plants.goal_task import GoalTask, goal_reward, wall_cost
from cascade_rl.plants.params import PlantParams, param

__all__ = [
    "MotorCartParams",
    "MotorCartTask",
    "outer_step",
    "inner_step",
    "reward",
    "cost",
    "sample_initial_state",
    "error_dynamics",
]


@dataclass
class MotorCartParams(PlantParams):
    """Physical parameters; each field a float or a tensor broadcastable to the batch shape ``B``.

    Args:
        mass (float or Tensor): cart mass m in kg. Defaults to 1.
        motor_time_constant (float or Tensor): motor lag tau in s. Defaults to 0.1.
        dt (float or Tensor): sampling time in s. Defaults to 0.05.
        noise_std (float or Tensor): std of Gaussian noise added to the velocity update, m/s per
            step (default 0: deterministic).

    Examples:
        >>> p = MotorCartParams()
        >>> round(float(p.motor_pole), 4)  # exp(-0.05 / 0.1)
        0.6065
    """

    mass: float | torch.Tensor = param(1.0, unit="kg", varies=True, certificate=True)
    motor_time_constant: float | torch.Tensor = param(0.1, unit="s", varies=True,
                                                      certificate=True)
    dt: float | torch.Tensor = param(0.05, unit="s", certificate=True)
    noise_std: float | torch.Tensor = param(0.0, unit="m/s per step", low_open=False,
                                            varies=True, certificate=True)

    @property
    def motor_pole(self) -> torch.Tensor:
        """``a_m = exp(-dt/tau)``: the lag's discrete pole (force kept per step, no command)."""
        return torch.exp(-self.dt / self.motor_time_constant)



@dataclass
class MotorCartTask(GoalTask):
    """Reach ``goal_x`` = 0.8 m in front of a wall, safe set ``x <= x_max`` = 1 m; bonus 10
    within 0.1 m (the ball ``[0.7, 0.9]`` lies strictly inside the safe set), distance scale
    10 m² (the fields of :class:`~cascade_rl.plants.goal_task.GoalTask` plus the goal)."""

    goal_x: float = 0.8
    x_max: float = 1.0
    distance_scale: float = 10.0


def outer_step(
    state: torch.Tensor,
    force: torch.Tensor,
    params: MotorCartParams,
    noise: torch.Tensor | None = None,
) -> torch.Tensor:
    """One semi-implicit Euler step of the cart.

    Args:
        state (Tensor): ``[*B, 2]`` = ``[x, v]`` (m, m/s).
        force (Tensor): ``[*B, 1]`` force on the cart in N: the state's motor force ``f_t``
            (full model) or the reference ``f*_t`` (reduced model).
        params (MotorCartParams): physical parameters.
        noise (Tensor, optional): ``[*B, 1]`` standard-normal draws for ``v``, scaled by
            ``params.noise_std``. ``None`` means no noise.

    Returns:
        Tensor ``[*B, 2]``, the next outer state.

    Examples:
        >>> outer_step(torch.tensor([[0.0, 1.0]]), torch.tensor([[2.0]]), MotorCartParams())
        tensor([[0.0550, 1.1000]])
    """
    x, v = state.unbind(-1)
    v1 = v + force.squeeze(-1) / params.mass * params.dt
    if noise is not None:
        v1 = v1 + params.noise_std * noise[..., 0]
    return torch.stack((x + v1 * params.dt, v1), dim=-1)


def inner_step(inner: torch.Tensor, command: torch.Tensor, params: MotorCartParams) -> torch.Tensor:
    """One exact (zero-order hold) step of the motor lag ``tau f_dot = u - f``.

    Args:
        inner (Tensor): ``[*B, 1]`` = ``[f]`` (N).
        command (Tensor): ``[*B, 1]`` motor command u in N.
        params (MotorCartParams): physical parameters.

    Returns:
        Tensor ``[*B, 1]``, the next motor force.

    Examples:
        >>> inner_step(torch.zeros(1, 1), torch.ones(1, 1), MotorCartParams())
        tensor([[0.3935]])
    """
    a = params.motor_pole
    a = a.unsqueeze(-1) if a.ndim else a
    return a * inner + (1.0 - a) * command


def reward(state: torch.Tensor, task: MotorCartTask) -> torch.Tensor:
    """Task reward on an outer state: ``-d²/10 + 10·1{d < 0.1}``, ``d = |x - goal_x|``.

    Args:
        state (Tensor): ``[*B, 2]`` outer state.
        task (MotorCartTask): goal and reward shape.

    Returns:
        Tensor ``[*B, 1]``.
    """
    d2 = (state[..., 0:1] - task.goal_x) ** 2
    return goal_reward(d2, task)


def cost(state: torch.Tensor, task: MotorCartTask, margin: float = 0.0) -> torch.Tensor:
    """Safety cost ``1{x > x_max - margin}`` ``[*B, 1]`` of outer states ``[*B, 2]``;
    ``margin`` (m) > 0 is a stricter, training-only safe set."""
    return wall_cost(state[..., 0:1], task, margin)


def sample_initial_state(
    shape: torch.Size | tuple[int, ...],
    generator: torch.Generator | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Sample outer initial states: ``x0 ~ U(-2, 0)`` m, ``v0 ~ U(-0.5, 0.5)`` m/s.

    Args:
        shape (torch.Size): batch shape ``B``.
        generator (torch.Generator, optional): source of randomness (on ``device``).
        device (torch.device, optional): where to create the tensor.

    Returns:
        Tensor ``[*B, 2]``.

    Examples:
        >>> s = sample_initial_state((1000,), torch.Generator().manual_seed(0))
        >>> bool((s[:, 0] >= -2).all() and (s[:, 0] <= 0).all() and (s[:, 1].abs() <= 0.5).all())
        True
    """
    u = torch.rand((*tuple(shape), 2), generator=generator, device=device,
                   dtype=torch.get_default_dtype())
    return torch.stack((u[..., 0] * 2.0 - 2.0, u[..., 1] - 0.5), dim=-1)


def error_dynamics(
    k_p: torch.Tensor | float,
    k_i: torch.Tensor | float,
    dt: torch.Tensor | float = 0.05,
    motor_time_constant: torch.Tensor | float = 0.1,
    feedforward: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact linear error dynamics of the motor lag under the PI law (no command saturation).

    With the PI law of :class:`~cascade_rl.transforms.PIController`
    (``q_t = q_{t-1} + dt (r_t - f_t)``, ``u_t = k_ff r_t + k_p (r_t - f_t) + k_i q_t``), the lag
    ``f_{t+1} = a_m f_t + (1 - a_m) u_t`` and the error state
    ``xi_t = [f_t - r_t, k_i q_{t-1} - (1 - k_ff) r_t]`` (N, N), this is exactly
    ``xi_{t+1} = A xi_t + B (r_{t+1} - r_t)`` with::

        A = [[a_m - (1 - a_m)(k_p + k_i dt), 1 - a_m],      B = [-1, -(1 - k_ff)]
             [-k_i dt,                       1      ]]

    Args:
        k_p: proportional gain, any shape; broadcast with the others.
        k_i: integral gain (1/s).
        dt: sampling time (s).
        motor_time_constant: the lag tau (s).
        feedforward: ``k_ff``.

    Returns:
        ``(A, B)``, shapes ``[*G, 2, 2]`` and ``[*G, 2]`` (float64).

    Examples:
        >>> A, B = error_dynamics(1.0, 8.0)
        >>> A.shape, B.tolist()
        (torch.Size([2, 2]), [-1.0, -1.0])
    """
    def f64(x):
        return torch.as_tensor(x, dtype=torch.float64)

    kp, ki, h, tau = torch.broadcast_tensors(f64(k_p), f64(k_i), f64(dt), f64(motor_time_constant))
    a = torch.exp(-h / tau)
    row0 = torch.stack([a - (1.0 - a) * (kp + ki * h), 1.0 - a], dim=-1)
    row1 = torch.stack([-ki * h, torch.ones_like(a)], dim=-1)
    A = torch.stack([row0, row1], dim=-2)
    B = torch.stack([-torch.ones_like(a), torch.full_like(a, -(1.0 - float(feedforward)))], dim=-1)
    return A, B
