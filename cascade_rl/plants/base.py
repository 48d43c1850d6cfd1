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
from dataclasses import dataclass
from typing import ClassVar

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from cascade_rl.config.checks import check_range, fail
from cascade_rl.envs.closed_loop import ClosedLoopEnv
from cascade_rl.safety.certificate import ContractionCertificate

__all__ = ["CascadePlant", "EnvConfig", "InnerLoopConfig", "GainAxis", "PlantLabels", "as_float64",
           "as_decimal"]


def as_float64(x) -> torch.Tensor:
    """Gains as float64, exactly (a Python float is not rounded through float32 first)."""
    return torch.as_tensor(x, dtype=torch.float64)


def as_decimal(x) -> float:
    """A float32 parameter as the decimal it was written as (``0.05``, not ``0.0500000007``)."""
    return float(f"{float(x):.7g}")


@dataclass
class EnvConfig:
    """What every plant's env config has (a plant subclasses it with its own fields).

    Attributes:
        plant (str): the plant class (import path) or a built-in short name.
        num_envs (int): parallel training envs.
        max_steps (int): horizon T in steps.
        noise_std (float): process-noise std on the outer velocity update (0: deterministic).
        cost_margin (float): training-only tightening of the safe set (the true cost is
            evaluated on transfer).
    """

    plant: str = ""
    num_envs: int = 64
    max_steps: int = 200
    noise_std: float = 0.0
    cost_margin: float = 0.0

    def check(self, p: str) -> None:
        check_range(f"{p}.num_envs", self.num_envs, 1, 1_000_000)
        check_range(f"{p}.max_steps", self.max_steps, 1, 100_000)
        check_range(f"{p}.noise_std", self.noise_std, 0, 10)
        check_range(f"{p}.cost_margin", self.cost_margin, 0, None)


@dataclass
class InnerLoopConfig:
    """Base of a plant's inner-loop config: the gains (named as in :attr:`CascadePlant.gains`)
    and whatever else the loop needs. ``check`` validates the gains against their axes."""

    def check(self, p: str, plant: CascadePlant | None = None) -> None:
        for axis in plant.gains if plant is not None else ():
            axis.check(f"{p}.{axis.name}", getattr(self, axis.name))


@dataclass(frozen=True)
class GainAxis:
    """One inner-loop gain: its name (the config key, the grid row key, the controller's gain),
    its heatmap label (matplotlib mathtext, with units) and its allowed range."""

    name: str
    label: str
    low: float = 0.0
    high: float = 1000.0
    low_open: bool = False

    def check(self, key: str, value) -> None:
        check_range(key, value, self.low, self.high, lo_open=self.low_open)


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


class CascadePlant(ABC):
    """A cascade plant as training, transfer, sweep, certify and report see it.

    Class attributes:
        name (str): short name, used in file names and messages.
        env_config (type): the plant's :class:`EnvConfig` subclass (the ``env`` config node).
        inner_loop_config (type): its :class:`InnerLoopConfig` subclass (``inner_loop``).
        gains (tuple of GainAxis): the two inner-loop gains, in grid order (heatmap x, y).
        labels (PlantLabels): text for the report.
        obs_dim (int): size of the outer state and of ``"observation"``.
        reference_index (int): entry of the reduced action that is the inner reference.
        control_index (int): entry of the plant action driven by the inner loop.
        curriculum_anchor (tuple of float): default curriculum anchor (an outer state).
        obs_loc, obs_scale (tuple of float): fixed observation scaling of the networks.
        wall (tuple, optional): ``(position_index, velocity_index, x_max)`` of the task's
            wall (safe set ``outer[position_index] <= x_max``), for the training-only
            look-ahead cost (``shaping.lookahead``); ``None``: the plant has no such wall.
        goal_index (tuple of int, optional): the outer-state entries whose distance to the
            goal the task rewards, for the goal shaping (``shaping.goal_coeff``).
    """

    name: ClassVar[str]
    env_config: ClassVar[type[EnvConfig]]
    inner_loop_config: ClassVar[type[InnerLoopConfig]]
    gains: ClassVar[tuple[GainAxis, GainAxis]]
    labels: ClassVar[PlantLabels]
    obs_dim: ClassVar[int]
    reference_index: ClassVar[int]
    control_index: ClassVar[int]
    curriculum_anchor: ClassVar[tuple[float, ...]]
    obs_loc: ClassVar[tuple[float, ...] | None] = None
    obs_scale: ClassVar[tuple[float, ...] | None] = None
    wall: ClassVar[tuple[int, int, float] | None] = None
    goal_index: ClassVar[tuple[int, ...] | None] = None

    @property
    def gain_names(self) -> tuple[str, ...]:
        return tuple(axis.name for axis in self.gains)

    def gain_values(self, inner_loop: InnerLoopConfig) -> dict[str, float]:
        """The gain pair of an inner-loop config, name -> value."""
        return {name: float(getattr(inner_loop, name)) for name in self.gain_names}

    # ------------------------------------------------------------------------------- envs
    @abstractmethod
    def make_reduced_env(self, env: EnvConfig, num_envs: int, *, cost_margin: float,
                         seed: int, device="cpu") -> EnvBase:
        """The reduced-order env (a :class:`~cascade_rl.envs.CascadeEnvBase`)."""

    @abstractmethod
    def make_closed_loop_env(self, env: EnvConfig, inner_loop: InnerLoopConfig, batch_size,
                             gains: Mapping[str, torch.Tensor], *, seed: int,
                             device="cpu") -> ClosedLoopEnv:
        """The closed-loop full-order env with per-env ``gains`` (name -> ``[*B]``) and the
        true cost (no training margin)."""

    @abstractmethod
    def sample_initial_state(self, shape, generator=None, device=None) -> torch.Tensor:
        """Outer initial states ``[*shape, obs_dim]`` (training and evaluation)."""

    @abstractmethod
    def final_distance(self, outer: torch.Tensor) -> torch.Tensor:
        """Distance of outer states ``[*B, obs_dim]`` to the goal, ``[*B]``."""

    @abstractmethod
    def action_bounds(self, env: EnvConfig) -> tuple[list[float], list[float]]:
        """The reduced action's bounds ``(low, high)`` (the env clips to them)."""

    # ------------------------------------------------------------------------ bound terms
    @abstractmethod
    def control_bounds(self, inner_loop: InnerLoopConfig) -> tuple[float, float]:
        """The plant's bounds ``(low, high)`` of the inner loop's control input (the entry at
        :attr:`control_index`): the full env clips the command to them, and a command below
        ``low`` or above ``high`` is saturation, where the linear certificate does not apply.
        ``low`` and ``high`` are separate: a one-way actuator has ``low = 0``."""

    @abstractmethod
    def certificate(self, gains: Mapping[str, torch.Tensor], *, env: EnvConfig,
                    inner_loop: InnerLoopConfig, margin: float) -> ContractionCertificate:
        """Lyapunov certificate of the inner loop's linear error dynamics, per gain ``[G]``."""

    @abstractmethod
    def initial_error_state(self, td: TensorDictBase, env: ClosedLoopEnv,
                            gains: Mapping[str, torch.Tensor] | None) -> torch.Tensor:
        """The certificate's error state ``xi_0`` ``[*B, n]`` (float64) from the first step's
        tensordict of a closed-loop rollout (``gains`` ``[G]`` for a ``[G, N]`` batch;
        ``None``: the env's own)."""

    @abstractmethod
    def lipschitz(self, env: EnvConfig) -> torch.Tensor:
        """TV Lipschitz constant of the reduced kernel per unit of tracking error."""

    @abstractmethod
    def settings(self, env: EnvConfig, inner_loop: InnerLoopConfig) -> dict:
        """The plant's entries of the ``"settings"`` block of ``transfer``/``sweep`` JSON."""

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
        return None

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
        ``make_critic``."""
        kw = {"obs_dim": self.obs_dim}
        if self.obs_loc is not None:
            kw.update(obs_loc=list(self.obs_loc), obs_scale=list(self.obs_scale))
        return kw
