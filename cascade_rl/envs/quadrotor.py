"""Reduced- and full-order planar quadrotor envs (SPEC §1-§2) on the one quadrotor physics.

Key layout (batch shape ``B``):

============================  ==========  ================================================
key                           shape       meaning
============================  ==========  ================================================
``"observation"``             ``[*B, 4]``  ``[p_x, v_x, p_z, v_z]`` (m, m/s): outer state
``"inner_state"`` (full)      ``[*B, 2]``  ``[theta, theta_dot]`` (rad, rad/s)
``"action"`` (reduced)        ``[*B, 2]``  ``[dF, theta*]`` (N, rad), ``F = m g + dF``
``"action"`` (full)           ``[*B, 2]``  ``[F, M]`` (N, N·m)
``"step_count"``              ``[*B, 1]``  steps since reset (int64)
``("next", "reward")``        ``[*B, 1]``  task reward of the post-step state
``("next", "cost")``          ``[*B, 1]``  ``1{p_x > 9 - cost_margin}`` of the post-step state
============================  ==========  ================================================
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchrl.data import Bounded

from cascade_rl.envs.base import CascadeEnvBase
from cascade_rl.plants import quadrotor as quad
from cascade_rl.validation import check_positive

__all__ = ["ReducedQuadrotorEnv", "FullQuadrotorEnv"]


class _QuadrotorEnv(CascadeEnvBase):
    """Shared parameters, sampling, reward and cost of the two quadrotor envs."""

    def __init__(
        self,
        state_dims,
        action_low,
        action_high,
        *,
        params: quad.QuadrotorParams | None,
        task: quad.QuadrotorTask | None,
        cost_margin: float,
        batch_size,
        device,
        max_steps: int,
        seed: int | None,
    ):
        params = params or quad.QuadrotorParams()
        batch = torch.Size([batch_size] if isinstance(batch_size, int) else batch_size)
        for name in ("mass", "gravity", "inertia", "dt", "noise_std"):
            value = getattr(params, name)
            try:
                ok = torch.broadcast_shapes(value.shape, batch) == batch
            except RuntimeError:
                ok = False
            if not ok:
                raise ValueError(
                    f"params.{name} of shape {tuple(value.shape)} does not broadcast to the "
                    f"batch shape {tuple(batch)}"
                )
        self.params = params.to(device)
        self.task = task or quad.QuadrotorTask()
        self.cost_margin = float(check_positive("cost_margin", cost_margin, allow_zero=True))
        super().__init__(
            state_dims,
            action_low,
            action_high,
            batch_size=batch,
            device=device,
            max_steps=max_steps,
            seed=seed,
        )

    def _outer_noise(self, shape: torch.Size) -> torch.Tensor | None:
        if not bool((self.params.noise_std > 0).any()):
            return None
        return torch.randn((*shape, 2), generator=self.rng, device=self.device)

    def _sample_state(self, shape):
        return {"observation": quad.sample_initial_state(shape, self.rng, self.device)}

    def _reward_cost(self, next_state):
        s = next_state["observation"]
        return quad.reward(s, self.task), quad.cost(s, self.task, self.cost_margin)


class ReducedQuadrotorEnv(_QuadrotorEnv):
    """Reduced-order quadrotor: the pitch reference ``theta*`` is an input (paper §VI).

    State ``"observation"`` = ``[p_x, v_x, p_z, v_z]``; action ``[dF, theta*]`` clipped to
    ``[-dF_max, dF_max] × [-theta_max, theta_max]``.

    Keyword Args:
        batch_size (int or sequence of int): batch shape ``B``. Defaults to 1.
        device (torch.device or str): Defaults to ``"cpu"``.
        params (QuadrotorParams, optional): physics; fields may carry the batch shape.
        task (QuadrotorTask, optional): goal and safe set.
        max_steps (int): horizon T. Defaults to 200 (10 s).
        dF_max (float): thrust-increment bound in N. Defaults to 5.
        theta_max (float): pitch-reference bound in rad. Defaults to 0.5.
        cost_margin (float): training-only tightening of the safe set in m (cost
            ``1{p_x > 9 - cost_margin}``). Defaults to 0.
        seed (int, optional): seed of the env's generator.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = ReducedQuadrotorEnv(batch_size=[4], seed=0)
        >>> check_env_specs(env)
        >>> env.rollout(3)["next", "cost"].shape
        torch.Size([4, 3, 1])
    """

    def __init__(
        self,
        *,
        batch_size: int | Sequence[int] = 1,
        device: torch.device | str = "cpu",
        params: quad.QuadrotorParams | None = None,
        task: quad.QuadrotorTask | None = None,
        max_steps: int = 200,
        dF_max: float = 5.0,
        theta_max: float = 0.5,
        cost_margin: float = 0.0,
        seed: int | None = None,
    ):
        spec = self.reduced_action_spec((), dF_max, theta_max)
        super().__init__(
            {"observation": 4},
            spec.space.low,
            spec.space.high,
            params=params,
            task=task,
            cost_margin=cost_margin,
            batch_size=batch_size,
            device=device,
            max_steps=max_steps,
            seed=seed,
        )

    @staticmethod
    def reduced_action_spec(
        batch_size: Sequence[int], dF_max: float = 5.0, theta_max: float = 0.5, device=None
    ) -> Bounded:
        """Reduced action spec: ``[dF, theta*] ∈ [-dF_max, dF_max] × [-theta_max, theta_max]``."""
        dF_max = float(check_positive("dF_max", dF_max))
        theta_max = float(check_positive("theta_max", theta_max))
        high = torch.tensor([dF_max, theta_max], device=device).expand(*batch_size, 2)
        return Bounded(-high.clone(), high.clone(), device=device)

    def _transition(self, state, action):
        hover = self.params.hover_thrust
        thrust = hover.unsqueeze(-1) if hover.ndim else hover  # [*B, 1] or scalar
        obs = state["observation"]
        next_obs = quad.outer_step(
            obs,
            thrust + action[..., 0:1],
            action[..., 1:2],
            self.params,
            self._outer_noise(obs.shape[:-1]),
        )
        return {"observation": next_obs}


class FullQuadrotorEnv(_QuadrotorEnv):
    """Full-order quadrotor with inputs ``[F, M]`` (thrust in N, pitch moment in N·m).

    State: ``"observation"`` = ``[p_x, v_x, p_z, v_z]`` and ``"inner_state"`` =
    ``[theta, theta_dot]`` (zeros at reset unless given). Actions are clipped to
    ``F ∈ [m g - dF_max, m g + dF_max]`` (so the closed loop applies the same thrust as the
    reduced model) and ``|M| <= moment_max``.

    Keyword Args:
        batch_size, device, params, task, max_steps, cost_margin, seed: as
            :class:`ReducedQuadrotorEnv`.
        dF_max (float): thrust bound around hover in N. Defaults to 5.
        moment_max (float): pitch-moment bound in N·m. Defaults to 10 (our choice: far above
            what the paper's gain grid commands, so it never binds there).

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = FullQuadrotorEnv(batch_size=[2], seed=0)
        >>> check_env_specs(env)
        >>> env.reset()["inner_state"]
        tensor([[0., 0.],
                [0., 0.]])
    """

    def __init__(
        self,
        *,
        batch_size: int | Sequence[int] = 1,
        device: torch.device | str = "cpu",
        params: quad.QuadrotorParams | None = None,
        task: quad.QuadrotorTask | None = None,
        max_steps: int = 200,
        dF_max: float = 5.0,
        moment_max: float = 10.0,
        cost_margin: float = 0.0,
        seed: int | None = None,
    ):
        dF_max = float(check_positive("dF_max", dF_max))
        moment_max = float(check_positive("moment_max", moment_max))
        hover = (params or quad.QuadrotorParams()).hover_thrust
        if hover.ndim:
            raise ValueError(
                "FullQuadrotorEnv's thrust bounds need a scalar mass and gravity; per-env masses "
                "are supported by ReducedQuadrotorEnv and the physics functions"
            )
        hover = float(hover)
        super().__init__(
            {"observation": 4, "inner_state": 2},
            torch.tensor([hover - dF_max, -moment_max]),
            torch.tensor([hover + dF_max, moment_max]),
            params=params,
            task=task,
            cost_margin=cost_margin,
            batch_size=batch_size,
            device=device,
            max_steps=max_steps,
            seed=seed,
        )

    def _sample_state(self, shape):
        state = super()._sample_state(shape)
        state["inner_state"] = torch.zeros((*shape, 2), device=self.device)
        return state

    def _transition(self, state, action):
        obs, inner = state["observation"], state["inner_state"]
        next_obs = quad.outer_step(
            obs, action[..., 0:1], inner[..., 0:1], self.params, self._outer_noise(obs.shape[:-1])
        )
        return {
            "observation": next_obs,
            "inner_state": quad.inner_step(inner, action[..., 1:2], self.params),
        }
