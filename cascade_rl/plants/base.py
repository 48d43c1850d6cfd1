"""The typed interface every cascade plant implements (``docs/new_plant.md``).

A plant is one package: its physics, its envs, the error dynamics and certificate terms the
theorem needs, its config schemas and its labels. The rest of cascade_rl (training, the gain
grid, the report, the CLIs) talks to it only through :class:`CascadePlant` and never branches
on a plant's name or on its gain names. A plant is selected by config: ``env.plant`` is the
import path of its class (``my_pkg.my_plant.MyPlant``) or the short name of a built-in one.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import ClassVar

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded
from torchrl.envs import EnvBase

from cascade_rl.config.checks import fail
from cascade_rl.envs.closed_loop import ClosedLoopEnv
from cascade_rl.envs.physics import CascadePhysics
from cascade_rl.envs.plant_env import ReducedEnv
from cascade_rl.plants.declarations import PlantLabels, PlantTask, SafetyModel
from cascade_rl.plants.schema import EnvConfig, GainAxis, InnerLoopConfig
from cascade_rl.safety.certificate import ContractionCertificate, lyapunov_certificate

__all__ = ["CascadePlant", "REQUIRED_ATTRIBUTES", "declaration_errors"]


#: What a plant class must declare: the class attributes and the methods (``get_plant`` names
#: every missing one at once).
REQUIRED_ATTRIBUTES = ("name", "physics", "env_config", "inner_loop_config", "gains", "labels",
                       "task", "safety")

#: What each declared class attribute must be: a test of the value and its description.
_KINDS = {
    "name": (lambda v: isinstance(v, str) and bool(v), "a non-empty str"),
    "physics": (lambda v: isinstance(v, CascadePhysics), "a CascadePhysics"),
    "env_config": (lambda v: isinstance(v, type) and issubclass(v, EnvConfig),
                   "an EnvConfig subclass"),
    "inner_loop_config": (lambda v: isinstance(v, type) and issubclass(v, InnerLoopConfig),
                          "an InnerLoopConfig subclass"),
    "gains": (lambda v: isinstance(v, tuple) and bool(v)
              and all(isinstance(a, GainAxis) for a in v), "a non-empty tuple of GainAxis"),
    "labels": (lambda v: isinstance(v, PlantLabels), "a PlantLabels"),
    "task": (lambda v: isinstance(v, PlantTask), "a PlantTask"),
    "safety": (lambda v: isinstance(v, SafetyModel), "a SafetyModel"),
}


def declaration_errors(cls: type) -> list[str]:
    """What a :class:`CascadePlant` subclass leaves out or declares as the wrong kind, every
    piece at once: ``"task"`` (missing), ``"params()"`` (a missing method), ``"gains (a
    non-empty tuple of GainAxis, got list)"``."""
    errors = []
    for attr in REQUIRED_ATTRIBUTES:
        if not hasattr(cls, attr):
            errors.append(attr)
        elif not _KINDS[attr][0](getattr(cls, attr)):
            errors.append(f"{attr} ({_KINDS[attr][1]}, got {type(getattr(cls, attr)).__name__})")
    return errors + [f"{m}()" for m in sorted(getattr(cls, "__abstractmethods__", ()))]


class CascadePlant(ABC):
    """A cascade plant as training, transfer, sweep, certify and report see it.

    A plant declares its physics (the generic envs' functions, sizes and layout), two config
    schemas, its gains, three small frozen groups (task, safety model, labels) and four methods
    (:meth:`params`, :meth:`action_bounds`, :meth:`make_closed_loop_env`, :meth:`settings`);
    the rest is derived here.

    Class attributes:
        name (str): short name, used in file names and messages.
        physics (CascadePhysics): the dynamics the generic envs step; its ``outer_dim`` is the
            observation size, its ``sample_outer`` the initial-state law, its
            ``reference_index``/``control_index`` the cascade's layout.
        env_config (type): the plant's :class:`EnvConfig` subclass (the ``env`` config node).
        inner_loop_config (type): its :class:`InnerLoopConfig` subclass (``inner_loop``).
        gains (tuple of GainAxis): the inner-loop gains, in grid order (heatmap x, y).
        task (PlantTask): anchor, distance, wall, goal entries, observation scaling.
        safety (SafetyModel): error dynamics and state, Lipschitz constant, control bounds,
            transition gap.
        labels (PlantLabels): text for the report.
    """

    name: ClassVar[str]
    physics: ClassVar[CascadePhysics]
    env_config: ClassVar[type[EnvConfig]]
    inner_loop_config: ClassVar[type[InnerLoopConfig]]
    gains: ClassVar[tuple[GainAxis, ...]]
    task: ClassVar[PlantTask]
    safety: ClassVar[SafetyModel]
    labels: ClassVar[PlantLabels]

    # ----------------------------------------------------------------------- declared
    @abstractmethod
    def params(self, env: EnvConfig):
        """The physics' parameters for an env config (e.g. its ``noise_std``)."""

    @abstractmethod
    def action_bounds(self, env: EnvConfig) -> tuple[list[float], list[float]]:
        """The reduced action's bounds ``(low, high)`` (the env clips to them)."""

    @abstractmethod
    def make_closed_loop_env(self, env: EnvConfig, inner_loop: InnerLoopConfig, batch_size,
                             gains: Mapping[str, torch.Tensor], *, seed: int,
                             device="cpu") -> ClosedLoopEnv:
        """The closed-loop full-order env with per-env ``gains`` (name -> ``[*B]``) and the
        true cost (no training margin)."""

    @abstractmethod
    def settings(self, env: EnvConfig, inner_loop: InnerLoopConfig) -> dict:
        """The plant's entries of the ``"settings"`` block of ``transfer``/``sweep`` JSON."""

    # ------------------------------------------------------------------------ derived
    @property
    def gain_names(self) -> tuple[str, ...]:
        return tuple(axis.name for axis in self.gains)

    def gain_values(self, inner_loop: InnerLoopConfig) -> dict[str, float]:
        """The gain pair of an inner-loop config, name -> value."""
        return {name: float(getattr(inner_loop, name)) for name in self.gain_names}

    @property
    def obs_dim(self) -> int:
        """Size of the outer state and of ``"observation"``."""
        return self.physics.outer_dim

    @property
    def reference_index(self) -> int:
        """Entry of the reduced action that is the inner reference."""
        return self.physics.reference_index

    @property
    def control_index(self) -> int:
        """Entry of the plant action driven by the inner loop."""
        return self.physics.control_index

    @property
    def curriculum_anchor(self) -> tuple[float, ...]:
        return self.task.anchor

    @property
    def wall(self) -> tuple[int, int, float] | None:
        return self.task.wall

    @property
    def goal_index(self) -> tuple[int, ...] | None:
        return self.task.goal_index

    def make_reduced_env(self, env: EnvConfig, num_envs: int, *, cost_margin: float,
                         seed: int, device="cpu") -> EnvBase:
        """The reduced-order env: :class:`~cascade_rl.envs.plant_env.ReducedEnv` of the
        physics, clipped to :meth:`action_bounds`."""
        low, high = self.action_bounds(env)
        return ReducedEnv(self.physics, torch.tensor(low), torch.tensor(high),
                          params=self.params(env), batch_size=[num_envs], device=device,
                          max_steps=env.max_steps, cost_margin=cost_margin, seed=seed)

    def reduced_action_spec(self, env: EnvConfig, batch_size, device=None) -> Bounded:
        """The reduced action's spec ``[*batch_size, n_a]`` from :meth:`action_bounds`: what a
        closed loop's inner loop clips the policy's action to (its action spec)."""
        low, high = (torch.tensor(b, device=device) for b in self.action_bounds(env))
        return Bounded(low.expand(*batch_size, -1).clone(), high.expand(*batch_size, -1).clone(),
                       device=device)

    def sample_initial_state(self, shape, generator=None, device=None) -> torch.Tensor:
        """Outer initial states ``[*shape, obs_dim]`` (training and evaluation)."""
        return self.physics.sample_outer(shape, generator, device)

    def final_distance(self, outer: torch.Tensor) -> torch.Tensor:
        """Distance of outer states ``[*B, obs_dim]`` to the goal, ``[*B]``."""
        return self.task.final_distance(outer)

    def control_bounds(self, inner_loop: InnerLoopConfig) -> tuple[float, float]:
        """The bounds ``(low, high)`` of the inner loop's control input (the entry at
        :attr:`control_index`): a command below ``low`` or above ``high`` is saturation, where
        the linear certificate does not apply."""
        low, high = self.safety.control_bounds(inner_loop)
        return float(low), float(high)

    def certificate(self, gains: Mapping[str, torch.Tensor], *, env: EnvConfig,
                    inner_loop: InnerLoopConfig, margin: float) -> ContractionCertificate:
        """Lyapunov certificate of the inner loop's linear error dynamics, per gain ``[G]``."""
        A, B = self.safety.error_dynamics(gains, env, inner_loop)
        return lyapunov_certificate(A, B, margin=margin)

    def initial_error_state(self, td: TensorDictBase, env: ClosedLoopEnv,
                            gains: Mapping[str, torch.Tensor] | None) -> torch.Tensor:
        """The certificate's error state ``xi_t`` ``[*B, n]`` (float64) from a closed-loop
        step's tensordict (the rollout's first, or any: :func:`check_plant` uses every step)."""
        return self.safety.error_state(td, env, gains)

    def lipschitz(self, env: EnvConfig) -> torch.Tensor:
        """TV Lipschitz constant of the reduced kernel per unit of tracking error."""
        return self.safety.lipschitz(env)

    def transition_gap(self, td: TensorDictBase,
                       env: EnvConfig) -> tuple[torch.Tensor, torch.Tensor] | None:
        """The coupling bound's inputs from one closed-loop step's tensordict (root: the state
        and the policy's action at ``t``; ``"next"``: the post-step state), or ``None`` where
        the plant has no such model (the coupling bound is then vacuous).

        Returns ``(gap, residual)``, both ``[*B, k]`` over the ``k`` noisy coordinates: ``gap
        = mu_full - mu_red``, the difference of the means of the full and the reduced outer
        transition from the same outer state and action (the noise having covariance
        ``env.noise_std^2 I`` in both, and the rest of the outer state following from the noisy
        coordinates by the same map), and ``residual = x_{t+1} - mu_full``, the full step's
        realised noise (``noise_std`` times the standard-normal draw). See
        :mod:`cascade_rl.safety.coupling`.
        """
        gap = self.safety.transition_gap
        return None if gap is None else gap(td, env)

    def policy_bounds(self, env: EnvConfig, output_bound=None,
                      output_low=None) -> tuple[list[float], list[float]]:
        """The policy's own action bounds: :meth:`action_bounds` tightened entry by entry to
        ``[-output_low, output_bound]`` (``actor.output_bound``, ``actor.output_low``; ``None``:
        the env's, and symmetric).

        Raises:
            ConfigError: ``output_bound`` does not have one entry per action entry.
        """
        low, high = self.action_bounds(env)
        if output_bound is None:
            return list(low), list(high)
        if len(output_bound) != len(high):
            fail("actor.output_bound", list(output_bound),
                 f"null or {len(high)} bound(s), one per action entry of {self.name}")
        if output_low is not None and len(output_low) != len(high):
            fail("actor.output_low", list(output_low),
                 f"null or {len(high)} bound(s), one per action entry of {self.name}")
        below = output_bound if output_low is None else output_low
        return ([max(-b, lo) for b, lo in zip(below, low)],
                [min(b, h) for b, h in zip(output_bound, high)])

    def reference_bounds(self, env: EnvConfig) -> tuple[float, float]:
        """The env's bounds ``(low, high)`` of the inner reference (the entry at
        :attr:`reference_index` of :meth:`action_bounds`; the policy's output is clipped to
        them, each side on its own)."""
        low, high = self.action_bounds(env)
        return float(low[self.reference_index]), float(high[self.reference_index])

    def network_kwargs(self) -> dict:
        """Observation size and scaling for :func:`~cascade_rl.policy.network.make_actor` and
        ``make_critic``: the task's scaling, or none (loc 0, scale 1; not the networks' own
        default, which is the quadrotor's)."""
        n, task = self.obs_dim, self.task
        return {"obs_dim": n,
                "obs_loc": [0.0] * n if task.obs_loc is None else list(task.obs_loc),
                "obs_scale": [1.0] * n if task.obs_scale is None else list(task.obs_scale)}
