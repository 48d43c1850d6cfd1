"""The small frozen groups a plant declares besides its physics and schemas: the task it is
trained on (:class:`PlantTask`), what the certificate knows of it (:class:`SafetyModel`) and the
report's text (:class:`PlantLabels`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

__all__ = ["PlantLabels", "PlantTask", "SafetyModel"]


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
    """

    anchor: tuple[float, ...]
    final_distance: Callable[[torch.Tensor], torch.Tensor]
    wall: tuple[int, int, float] | None = None
    goal_index: tuple[int, ...] | None = None
    obs_loc: tuple[float, ...] | None = None
    obs_scale: tuple[float, ...] | None = None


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
        control_bounds (callable): ``inner_loop -> (low, high)`` of the inner loop's control
            input: outside them the loop saturates and the linear model does not apply (each
            side on its own: a one-way actuator has ``low = 0``).
        transition_gap (callable, optional): ``(td, env) -> (gap, residual)``, the coupling
            bound's inputs (see :meth:`CascadePlant.transition_gap`); ``None``: no such model.
    """

    error_dynamics: Callable
    error_state: Callable
    lipschitz: Callable
    control_bounds: Callable
    transition_gap: Callable | None = None
