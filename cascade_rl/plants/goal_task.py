"""What the built-in plants' tasks share: reach a goal, stay on one side of a wall.

``reward = -d² / distance_scale + goal_bonus · 1{d < goal_radius}`` with ``d`` the distance to
the goal, and ``cost = 1{x > x_max - margin}`` (margin > 0: a stricter, training-only safe set).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch

from cascade_rl.validation import check_positive

__all__ = ["GoalTask", "goal_reward", "wall_cost"]


@dataclass
class GoalTask:
    """Goal bonus, distance scale and wall of a task (a plant's task adds its goal).

    Args:
        x_max (float): the wall: safe set ``x <= x_max``.
        goal_radius (float): bonus radius (> 0).
        goal_bonus (float): bonus inside the radius.
        distance_scale (float): the squared distance is divided by this (> 0).
    """

    x_max: float = 0.0
    goal_radius: float = 0.1
    goal_bonus: float = 10.0
    distance_scale: float = 1.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("goal_radius", "distance_scale"):
                check_positive(f.name, value)
            elif not math.isfinite(value):
                raise ValueError(f"{f.name} must be finite, got {value}")


def goal_reward(d2: torch.Tensor, task: GoalTask) -> torch.Tensor:
    """``-d2 / distance_scale + goal_bonus · 1{d2 < goal_radius²}`` (``d2``: squared distance
    to the goal, ``[*B, 1]``)."""
    bonus = (d2 < task.goal_radius**2).to(d2.dtype) * task.goal_bonus
    return -d2 / task.distance_scale + bonus


def wall_cost(x: torch.Tensor, task: GoalTask, margin: float = 0.0) -> torch.Tensor:
    """``1{x > x_max - margin}`` of the wall coordinate ``x`` ``[*B, 1]``, as 0.0 / 1.0."""
    return (x > task.x_max - margin).to(x.dtype)
