"""Deterministic evaluation of a policy on a fixed set of initial conditions (SPEC §4, §6)."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cascade_rl.plants.quadrotor import QuadrotorTask

__all__ = ["evaluation_initial_states", "rollout_from", "episode_metrics", "is_trained"]


def evaluation_initial_states(n: int = 100, seed: int = 2024, *,
                              plant: str = "quadrotor") -> torch.Tensor:
    """The N evaluation initial conditions of SPEC §6, drawn once from a fixed seed.

    Args:
        n (int): number of initial conditions. Defaults to 100.
        seed (int): seed of the draw (the same set for every gain pair). Defaults to 2024.

    Keyword Args:
        plant (str): the plant (``env.name``) whose initial-state distribution is drawn.
            Defaults to ``"quadrotor"``.

    Returns:
        Tensor ``[n, obs_dim]`` of outer states (``[n, 4]`` for the quadrotor; inner state and
        filter start at zero).

    Examples:
        >>> torch.equal(evaluation_initial_states(5), evaluation_initial_states(5))
        True
    """
    from cascade_rl.envs.registry import get_plant

    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    return get_plant(plant).sample_initial_state((n,), torch.Generator().manual_seed(int(seed)))


@torch.no_grad()
def rollout_from(env: EnvBase, policy, initial_states: torch.Tensor,
                 max_steps: int | None = None) -> TensorDictBase:
    """Runs ``policy`` deterministically from given outer states for the full horizon.

    Args:
        env (EnvBase): a reduced or closed-loop env whose batch shape equals
            ``initial_states.shape[:-1]``.
        policy: a TensorDict module writing ``"action"``.
        initial_states (Tensor): ``[*B, obs_dim]`` outer states.
        max_steps (int, optional): defaults to the env's horizon.

    Returns:
        The rollout, ``[*B, T]``.
    """
    if initial_states.shape[:-1] != env.batch_size:
        raise ValueError(
            f"initial_states batch {tuple(initial_states.shape[:-1])} != env batch "
            f"{tuple(env.batch_size)}"
        )
    steps = max_steps or getattr(env, "max_steps", None) or env.base_env.max_steps
    td = env.reset(TensorDict({"observation": initial_states.to(env.device)}, env.batch_size))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return env.rollout(steps, policy, tensordict=td, auto_reset=False,
                           break_when_any_done=False)


def episode_metrics(rollout: TensorDictBase, task: QuadrotorTask | None = None, *,
                    plant: str = "quadrotor") -> dict:
    """Per-episode figures from a ``[*B, T]`` rollout, each a tensor ``[*B]``.

    Returns a dict with ``failed`` (any post-step cost), ``cost`` (steps with cost),
    ``return`` (undiscounted reward), ``final_distance`` (m, to the goal) and, when the rollout
    has them, ``tracking_error`` (mean ``|theta - theta*|`` over the episode, rad) and
    ``reference_variation`` (``sum_t |theta*_t - theta*_{t-1}|``, rad); for another ``plant``
    the same with its own goal and inner reference (the motor cart: ``|f - f*|``, N).
    """
    cost = rollout.get(("next", "cost"))[..., 0]
    final = rollout.get(("next", "observation"))[..., -1, :]
    if plant == "quadrotor":
        task = task or QuadrotorTask()
        distance = torch.hypot(final[..., 0] - task.goal_x, final[..., 2] - task.goal_z)
        ref_index = 1
    else:
        from cascade_rl.envs.registry import get_plant

        spec = get_plant(plant)
        distance, ref_index = spec.final_distance(final), spec.reference_index
    out = {
        "failed": (cost.sum(-1) >= 1),
        "cost": cost.sum(-1),
        "return": rollout.get(("next", "reward"))[..., 0].sum(-1),
        "final_distance": distance,
    }
    if ("next", "tracking_error") in rollout.keys(True):
        out["tracking_error"] = rollout.get(("next", "tracking_error"))[..., 0].mean(-1)
    ref = rollout.get("action")[..., ref_index]
    out["reference_variation"] = (ref[..., 1:] - ref[..., :-1]).abs().sum(-1)
    return out


def is_trained(metrics: dict, delta: float = 0.025, goal_distance: float = 0.25) -> bool:
    """SPEC §4 "trained": failure probability <= delta and mean final distance <= goal_distance.

    Args:
        metrics (dict): from :func:`episode_metrics` on the reduced model.
        delta (float): failure tolerance. Defaults to 0.025.
        goal_distance (float): "ends near the goal", in m (our choice). Defaults to 0.25.
    """
    p_fail = metrics["failed"].float().mean().item()
    dist = metrics["final_distance"].mean().item()
    return p_fail <= delta and math.isfinite(dist) and dist <= goal_distance
