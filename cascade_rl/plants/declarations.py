"""The small frozen groups a plant declares besides its physics and schemas: the task it is
trained on (:class:`PlantTask`), what the certificate knows of it (:class:`SafetyModel`) and the
report's text (:class:`PlantLabels`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

__all__ = ["Bounds", "PlantLabels", "PlantTask", "SafetyModel"]


@dataclass(frozen=True)
class Bounds:
    """Per-entry bounds read from a config: each entry a config field name (its value) or a
    number; ``low`` ``None``: ``-high`` entry by entry.

    Examples:
        >>> from types import SimpleNamespace
        >>> Bounds(("dF_max", "theta_max")).of(SimpleNamespace(dF_max=5.0, theta_max=0.5))
        ([-5.0, -0.5], [5.0, 0.5])
        >>> Bounds(("q_max",), low=(0.0,)).of(SimpleNamespace(q_max=1.0))
        ([0.0], [1.0])
    """

    high: tuple[str | float, ...]
    low: tuple[str | float, ...] | None = None

    def of(self, config) -> tuple[list[float], list[float]]:
        """``(low, high)`` as lists of floats for a config."""
        def value(v):
            return float(getattr(config, v)) if isinstance(v, str) else float(v)
        high = [value(h) for h in self.high]
        low = [-h for h in high] if self.low is None else [value(v) for v in self.low]
        if len(low) != len(high):
            raise ValueError(f"Bounds: {len(low)} low and {len(high)} high entries")
        return low, high


@dataclass(frozen=True)
class PlantLabels:
    """Text the report and the console print for a plant."""

    #: title of the tracking-error heatmap and its unit
    tracking_title: str
    tracking_unit: str
    #: the true safety cost, for messages (e.g. ``"1{p_x > 9}"``)
    cost_text: str
    #: why the analytic bound is vacuous where the inner loop's control input saturates
    saturated_reason: str


@dataclass(frozen=True)
class PlantTask:
    """What a plant's task declares for training; what is left out is not used.

    Attributes:
        anchor (tuple of float): the default curriculum anchor (an outer state).
        goal (object, optional): what the physics' ``reward_cost(s', task, margin)`` receives
            as ``task`` (the goal and safe set, e.g. a
            :class:`~cascade_rl.plants.goal_task.GoalTask`); ``None`` where it reads none.
        final_distance (callable): ``outer [*B, obs_dim] -> [*B]``, the distance to the goal
            (the unit of the goal coordinates; ``eval.goal_distance`` and ``eval.goal_radius``
            are in it).
        wall (tuple, optional): ``(position_index, velocity_index, x_max)``: the safe set
            ``outer[position_index] <= x_max``, for the training-only look-ahead cost
            (``shaping.lookahead``); ``None``: no wall, no look-ahead cost.
        goal_index (tuple of int, optional): the outer-state entries of the goal position, for
            the goal pull (``shaping.goal_coeff``) and the "trained" criterion's in-goal
            fraction (``eval.min_in_goal``); ``None``: neither.
        obs_loc, obs_scale (tuple of float, optional): the networks' fixed observation scaling
            (where the task's states lie); ``None``: none.
        policy_bound, policy_low (tuple of float, optional): the default actor's own output
            bounds, one entry per action entry: ``-policy_low <= a <= policy_bound``
            (``actor.plant_bound`` with ``actor.output_bound`` null reads them; the quadrotor's
            gentle brake: ``(5.0, 0.1)`` and ``(5.0, 0.3)``); ``None``: the env's bounds
            (``policy_low`` ``None``: symmetric).
    """

    anchor: tuple[float, ...]
    final_distance: Callable[[torch.Tensor], torch.Tensor]
    goal: Any = None
    wall: tuple[int, int, float] | None = None
    goal_index: tuple[int, ...] | None = None
    obs_loc: tuple[float, ...] | None = None
    obs_scale: tuple[float, ...] | None = None
    policy_bound: tuple[float, ...] | None = None
    policy_low: tuple[float, ...] | None = None


@dataclass(frozen=True)
class SafetyModel:
    """What the certificate knows of a plant (``docs/new_plant.md``, "Conventions"); checked by
    :func:`cascade_rl.plants.check.check_plant`.

    Attributes:
        error_dynamics (callable): ``(gains {name: [G]}, env, inner_loop) -> (A [G, n, n],
            B [G, n])``, float64: the unsaturated inner loop's exact
            ``xi_{t+1} = A xi_t + B (r_{t+1} - r_t)``.
        error_state (callable): ``(td, env, gains) -> xi [*B, n]`` (float64) from step ``t``'s
            closed-loop tensordict (``gains`` ``[G]`` for a ``[G, N]`` batch; ``None``: the
            env's own).
        lipschitz (callable): ``env -> L``: the TV Lipschitz constant of the reduced kernel per
            unit of tracking error.
        transition_gap (callable, optional): ``(td, env) -> (gap, residual)``, the coupling
            bound's inputs (see :meth:`CascadePlant.transition_gap`); ``None``: no such model.
    """

    error_dynamics: Callable
    error_state: Callable
    lipschitz: Callable
    transition_gap: Callable | None = None
