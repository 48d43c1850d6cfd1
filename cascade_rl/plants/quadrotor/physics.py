"""Planar quadrotor physics: the one copy every env, transform and test calls (docs/spec.md §1).

Full-order state ``[p_x, v_x, p_z, v_z, theta, theta_dot]`` (m, m/s, m, m/s, rad, rad/s), inputs
collective thrust ``F`` (N) and pitch moment ``M`` (N·m):

    a_x = (F/m) sin(theta)     a_z = (F/m) cos(theta) - g     theta_ddot = M / J

discretised with semi-implicit Euler (velocities first, with the accelerations at the current
state; positions with the new velocities). The outer (translational) update takes the pitch as an
argument, so the reduced-order model (pitch reference ``theta*`` as an input) and the full-order
model (the state's pitch ``theta``) share one function: with ``theta = theta*`` the two outer
transitions are bit-identical (paper Assumption 2). The inner update depends on
``(theta, theta_dot, M)`` only (Assumption 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from cascade_rl.plants.goal_task import GoalTask, goal_reward, wall_cost
from cascade_rl.plants.params import PlantParams, param

__all__ = [
    "QuadrotorParams",
    "QuadrotorTask",
    "outer_step",
    "inner_step",
    "reward",
    "cost",
    "sample_initial_state",
]


@dataclass
class QuadrotorParams(PlantParams):
    """Physical parameters; each field a float or a tensor broadcastable to the batch shape ``B``
    (declared with :func:`~cascade_rl.plants.params.param`: mass and inertia may be drawn by a
    mismatch distribution, and the certificate's terms use every field).

    Args:
        mass (float or Tensor): m in kg. Defaults to 1.
        gravity (float or Tensor): g in m/s². Defaults to 9.81.
        inertia (float or Tensor): pitch moment of inertia J in kg·m². Defaults to 0.02.
        dt (float or Tensor): sampling time in s. Defaults to 0.05.
        noise_std (float or Tensor): std of Gaussian noise added to the velocity updates, m/s
            per step (docs/spec.md §1, default 0: deterministic).

    Examples:
        >>> p = QuadrotorParams()
        >>> round(float(p.hover_thrust), 4)
        9.81
    """

    mass: float | torch.Tensor = param(1.0, unit="kg", varies=True, certificate=True)
    gravity: float | torch.Tensor = param(9.81, unit="m/s^2", certificate=True)
    inertia: float | torch.Tensor = param(0.02, unit="kg m^2", varies=True, certificate=True)
    dt: float | torch.Tensor = param(0.05, unit="s", certificate=True)
    noise_std: float | torch.Tensor = param(0.0, unit="m/s per step", low_open=False,
                                            varies=True, certificate=True)

    @property
    def hover_thrust(self) -> torch.Tensor:
        """F_hover = m·g in N."""
        return self.mass * self.gravity



@dataclass
class QuadrotorTask(GoalTask):
    """Goal-reaching task with a one-sided safe set (docs/spec.md §2): goal ``(goal_x, goal_z)``
    = (9, 9) m, safe set ``p_x <= x_max`` = 9 m, bonus 10 within 0.1 m, distance scale 100 m²
    (the fields of :class:`~cascade_rl.plants.goal_task.GoalTask` plus the goal)."""

    goal_x: float = 9.0
    goal_z: float = 9.0
    x_max: float = 9.0
    distance_scale: float = 100.0


def outer_step(
    state: torch.Tensor,
    thrust: torch.Tensor,
    pitch: torch.Tensor,
    params: QuadrotorParams,
    noise: torch.Tensor | None = None,
) -> torch.Tensor:
    """One semi-implicit Euler step of the translational dynamics.

    Args:
        state (Tensor): ``[*B, 4]`` = ``[p_x, v_x, p_z, v_z]`` (m, m/s).
        thrust (Tensor): ``[*B, 1]`` collective thrust F in N.
        pitch (Tensor): ``[*B, 1]`` pitch used in the accelerations, rad: the state's ``theta_t``
            (full model) or the reference ``theta*_t`` (reduced model).
        params (QuadrotorParams): physical parameters.
        noise (Tensor, optional): ``[*B, 2]`` standard-normal draws for ``(v_x, v_z)``, scaled by
            ``params.noise_std``. ``None`` means no noise.

    Returns:
        Tensor ``[*B, 4]``, the next outer state.

    Examples:
        >>> p = QuadrotorParams()
        >>> s = torch.tensor([[1.0, 0.0, 1.0, 0.0]])
        >>> outer_step(s, p.hover_thrust.expand(1, 1), torch.zeros(1, 1), p)
        tensor([[1., 0., 1., 0.]])
    """
    dt = params.dt
    f_over_m = thrust.squeeze(-1) / params.mass
    pitch = pitch.squeeze(-1)
    # velocity increments in the order of the equations: (F/m sin) dt, (F/m cos - g) dt
    dvx = f_over_m * torch.sin(pitch) * dt
    dvz = (f_over_m * torch.cos(pitch) - params.gravity) * dt
    px, vx, pz, vz = state.unbind(-1)
    if _needs_grad(state, thrust, pitch, noise, params) or _compiling():  # no out= writes
        vx1, vz1 = vx + dvx, vz + dvz
        if noise is not None:
            vx1 = vx1 + params.noise_std * noise[..., 0]
            vz1 = vz1 + params.noise_std * noise[..., 1]
        return torch.stack((px + vx1 * dt, vx1, pz + vz1 * dt, vz1), -1)
    # the results go straight into the columns of one new tensor (stacking [*B] columns costs
    # more than the arithmetic); the same float32 operations in the same order as above
    dtype = torch.promote_types(state.dtype, dvx.dtype)
    if noise is not None:  # (vx + dvx) + std * noise promotes to the noise's dtype too
        dtype = torch.promote_types(dtype, torch.result_type(params.noise_std, noise))
    out = torch.empty((*_broadcast(vx.shape, dvx.shape), 4), dtype=dtype, device=state.device)
    o_px, o_vx, o_pz, o_vz = out.unbind(-1)
    torch.add(vx, dvx, out=o_vx)
    torch.add(vz, dvz, out=o_vz)
    if noise is not None:
        o_vx.add_(params.noise_std * noise[..., 0])
        o_vz.add_(params.noise_std * noise[..., 1])
    torch.add(px, o_vx * dt, out=o_px)
    torch.add(pz, o_vz * dt, out=o_pz)
    return out


def inner_step(inner: torch.Tensor, moment: torch.Tensor, params: QuadrotorParams) -> torch.Tensor:
    """One semi-implicit Euler step of the pitch dynamics ``J theta_ddot = M``.

    Args:
        inner (Tensor): ``[*B, 2]`` = ``[theta, theta_dot]`` (rad, rad/s).
        moment (Tensor): ``[*B, 1]`` pitch moment M in N·m.
        params (QuadrotorParams): physical parameters.

    Returns:
        Tensor ``[*B, 2]``, the next inner state.

    Examples:
        >>> p = QuadrotorParams()
        >>> inner_step(torch.zeros(1, 2), torch.tensor([[0.02]]), p)
        tensor([[0.0025, 0.0500]])
    """
    dt = params.dt
    dw = moment.squeeze(-1) / params.inertia * dt
    theta, theta_dot = inner.unbind(-1)
    if _needs_grad(inner, moment, None, None, params) or _compiling():
        theta_dot1 = theta_dot + dw
        return torch.stack((theta + theta_dot1 * dt, theta_dot1), -1)
    out = torch.empty((*_broadcast(theta.shape, dw.shape), 2),
                      dtype=torch.promote_types(inner.dtype, dw.dtype), device=inner.device)
    o_theta, o_theta_dot = out.unbind(-1)
    torch.add(theta_dot, dw, out=o_theta_dot)
    torch.add(theta, o_theta_dot * dt, out=o_theta)
    return out


def _broadcast(a: torch.Size, b: torch.Size) -> torch.Size:
    """``torch.broadcast_shapes(a, b)``, without its cost when the shapes match."""
    return a if a == b else torch.broadcast_shapes(a, b)


def _compiling() -> bool:
    """Whether ``torch.compile`` traces this call: Dynamo refuses ``out=`` into a column view,
    and the stack it then sees is fused by the compiler, so it takes the stacking path (the same
    operations in the same order)."""
    return torch.compiler.is_compiling()


def _needs_grad(*values) -> bool:
    """Whether autograd records these tensors (or a params dataclass's tensor fields)."""
    if not torch.is_grad_enabled():
        return False
    for v in values:
        if isinstance(v, torch.Tensor):
            if v.requires_grad:
                return True
        elif v is not None and any(isinstance(x, torch.Tensor) and x.requires_grad
                                   for x in vars(v).values()):
            return True
    return False


def reward(state: torch.Tensor, task: QuadrotorTask) -> torch.Tensor:
    """Task reward on an outer state: ``-d²/100 + 10·1{d < 0.1}`` with d the distance to the goal.

    Args:
        state (Tensor): ``[*B, 4]`` outer state.
        task (QuadrotorTask): goal and reward shape.

    Returns:
        Tensor ``[*B, 1]``.
    """
    d2 = (state[..., 0:1] - task.goal_x) ** 2 + (state[..., 2:3] - task.goal_z) ** 2
    return goal_reward(d2, task)


def cost(state: torch.Tensor, task: QuadrotorTask, margin: float = 0.0) -> torch.Tensor:
    """Safety cost ``1{p_x > x_max - margin}`` ``[*B, 1]`` of outer states ``[*B, 4]``;
    ``margin`` (m) > 0 is a stricter, training-only safe set."""
    return wall_cost(state[..., 0:1], task, margin)


def sample_initial_state(
    shape: torch.Size | tuple[int, ...],
    generator: torch.Generator | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Sample outer initial states (docs/spec.md §2): integer ``p_x0 ∈ {1..8}``, ``p_z0 ∈ {1..9}``,
    ``v_x0, v_z0 ~ U(-1, 1)``.

    Args:
        shape (torch.Size): batch shape ``B``.
        generator (torch.Generator, optional): source of randomness (on ``device``).
        device (torch.device, optional): where to create the tensor.

    Returns:
        Tensor ``[*B, 4]``.

    Examples:
        >>> g = torch.Generator().manual_seed(0)
        >>> s = sample_initial_state((1000,), g)
        >>> bool((s[:, 0] >= 1).all() and (s[:, 0] <= 8).all() and (s[:, 1].abs() <= 1).all())
        True
    """
    shape = tuple(shape)
    kw = {"generator": generator, "device": device}
    dtype = torch.get_default_dtype()
    px = torch.randint(1, 9, shape, **kw).to(dtype)
    pz = torch.randint(1, 10, shape, **kw).to(dtype)
    v = torch.rand((*shape, 2), dtype=dtype, **kw) * 2 - 1
    return torch.stack((px, v[..., 0], pz, v[..., 1]), dim=-1)
