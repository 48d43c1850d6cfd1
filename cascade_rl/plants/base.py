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
from dataclasses import fields, is_dataclass
from typing import ClassVar

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded
from torchrl.envs import EnvBase

from cascade_rl.config.checks import fail
from cascade_rl.envs.base import INNER_STATE
from cascade_rl.envs.closed_loop import ClosedLoopEnv, check_gain_shapes
from cascade_rl.envs.physics import CascadePhysics
from cascade_rl.envs.plant_env import FullEnv, ReducedEnv
from cascade_rl.plants.declarations import Bounds, PlantLabels, PlantTask, SafetyModel
from cascade_rl.plants.deployment import Deployment
from cascade_rl.plants.schema import EnvConfig, GainAxis, InnerLoopConfig, as_decimal
from cascade_rl.safety.certificate import ContractionCertificate, lyapunov_certificate
from cascade_rl.transforms import (
    ActuatorLag,
    InnerLoop,
    InnerLoopController,
    MeasurementDelay,
    MeasurementNoise,
    ReferenceRateFilter,
)
from cascade_rl.transforms.deployment import MEASURED_INNER_STATE

__all__ = ["CascadePlant", "REQUIRED_ATTRIBUTES", "declaration_errors"]


#: What a plant class must declare: the class attributes and the methods (``get_plant`` names
#: every missing one at once).
REQUIRED_ATTRIBUTES = ("name", "physics", "env_config", "inner_loop_config", "gains", "labels",
                       "task", "safety", "action", "control")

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
    "action": (lambda v: isinstance(v, Bounds), "a Bounds (of env config fields)"),
    "control": (lambda v: isinstance(v, Bounds), "a Bounds (of inner_loop config fields)"),
}

#: What replaces each member of the previous interface (``docs/new_plant.md``, "Migrating"):
#: a plant that still defines one gets this line from :func:`declaration_errors`.
MIGRATION = {
    "make_closed_loop_env": "make_closed_loop_env() is derived now (closed_loop_env): declare "
                            "controller(gains, params, inner_loop) (and reference_filter() if "
                            "the law reads a reference rate), `control` and physics.input_offset",
    "params": "params() is derived now: the physics' params class filled from the env config "
              "fields of the same names (declare the fields with param())",
    "action_bounds": "action_bounds() is derived now: declare `action = Bounds(high=(env "
                     "config field names or numbers, ...), low=...)`",
    "settings": "settings() is derived now (nominal params, the plant's env and inner-loop "
                "config fields)",
    "safety.control_bounds": "SafetyModel(control_bounds=) is gone: declare `control = "
                             "Bounds(high=(inner_loop field names or numbers,), low=...)`",
    "physics.task": "CascadePhysics(task=) is gone: the one task is the plant's PlantTask; "
                    "the object reward_cost receives is PlantTask(goal=...)",
    "pass-through properties": "plant.obs_dim, reference_index, control_index -> "
                               "plant.physics.outer_dim, .reference_index, .control_index; "
                               "curriculum_anchor, wall, goal_index, final_distance -> "
                               "plant.task.anchor, .wall, .goal_index, .final_distance; "
                               "sample_initial_state -> plant.physics.sample_outer; "
                               "initial_error_state, lipschitz -> plant.safety.error_state, "
                               ".lipschitz",
}


def declaration_errors(cls: type) -> list[str]:
    """What a :class:`CascadePlant` subclass leaves out or declares as the wrong kind, every
    piece at once: ``"task"`` (missing), ``"controller()"`` (a missing method), ``"gains (a
    non-empty tuple of GainAxis, got list)"``, and for a member of the previous interface the
    line saying what replaces it (:data:`MIGRATION`)."""
    errors = []
    for attr in REQUIRED_ATTRIBUTES:
        if not hasattr(cls, attr):
            errors.append(attr)
        elif not _KINDS[attr][0](getattr(cls, attr)):
            errors.append(f"{attr} ({_KINDS[attr][1]}, got {type(getattr(cls, attr)).__name__})")
    errors += [f"{m}()" for m in sorted(getattr(cls, "__abstractmethods__", ()))]
    if errors:  # a plant of the previous interface: what replaces each member it still has
        errors += [MIGRATION[m] for m in ("make_closed_loop_env", "params", "action_bounds",
                                          "settings")
                   if any(m in k.__dict__ for k in cls.__mro__ if k is not CascadePlant)]
    return errors


class CascadePlant(ABC):
    """A cascade plant as training, transfer, sweep, certify and report see it.

    A plant declares what is inherent to it: its physics (the generic envs' functions, sizes,
    layout and parameter class), two config schemas, its gains, its task, what the certificate
    knows of it (:class:`SafetyModel`), its labels, the bounds of the reduced action
    (:attr:`action`) and of the inner loop's control input (:attr:`control`), and the inner
    loop's law (:meth:`controller`, with :meth:`reference_filter` if the law reads a reference
    rate). The rest is derived here: :meth:`params`, :meth:`action_bounds`, the reduced env,
    :meth:`closed_loop_env` (for any :class:`~cascade_rl.plants.deployment.Deployment`),
    :meth:`settings`, the certificate, the policy's bounds.

    Class attributes:
        name (str): short name, used in file names and messages.
        physics (CascadePhysics): the dynamics the generic envs step; its ``outer_dim`` is the
            observation size, its ``sample_outer`` the initial-state law, its
            ``reference_index``/``control_index`` the cascade's layout, its ``params`` the
            parameter class (fields declared with :func:`~cascade_rl.plants.param`).
        env_config (type): the plant's :class:`EnvConfig` subclass (the ``env`` config node).
        inner_loop_config (type): its :class:`InnerLoopConfig` subclass (``inner_loop``).
        gains (tuple of GainAxis): the inner-loop gains, in grid order (heatmap x, y).
        task (PlantTask): the task: what ``reward_cost`` receives (``goal``), anchor, distance,
            wall, goal entries, observation scaling.
        safety (SafetyModel): error dynamics and state, Lipschitz constant, transition gap.
        labels (PlantLabels): text for the report.
        action (Bounds): the reduced action's bounds, by env config field (``Bounds(("dF_max",
            "theta_max"))``: ``[-dF_max, -theta_max]`` to ``[dF_max, theta_max]``).
        control (Bounds): the bounds of the control input (the plant input's entry
            ``physics.control_index``), by inner-loop config field: the full plant clips it
            there, and outside them the linear certificate does not apply.
    """

    name: ClassVar[str]
    physics: ClassVar[CascadePhysics]
    env_config: ClassVar[type[EnvConfig]]
    inner_loop_config: ClassVar[type[InnerLoopConfig]]
    gains: ClassVar[tuple[GainAxis, ...]]
    task: ClassVar[PlantTask]
    safety: ClassVar[SafetyModel]
    labels: ClassVar[PlantLabels]
    action: ClassVar[Bounds]
    control: ClassVar[Bounds]

    # ----------------------------------------------------------------------- declared
    @abstractmethod
    def controller(self, gains: Mapping[str, torch.Tensor], params,
                   inner_loop: InnerLoopConfig) -> InnerLoopController:
        """The inner loop's law with per-env ``gains`` (name -> tensor ``[*B]``), designed from
        ``params`` (the NOMINAL parameters: the controller never knows the deployed plant).
        Its ``inputs`` name what it reads besides the inner state, its ``tracked_index`` the
        tracked inner-state entries."""

    def reference_filter(self, params, inner_loop: InnerLoopConfig) -> ReferenceRateFilter | None:
        """The reference-rate filter the law reads (``"reference_rate_estimate"``), or ``None``
        (the default: a law that reads no reference rate)."""
        return None

    # ------------------------------------------------------------------------ derived
    @property
    def gain_names(self) -> tuple[str, ...]:
        return tuple(axis.name for axis in self.gains)

    def gain_values(self, inner_loop: InnerLoopConfig) -> dict[str, float]:
        """The gain pair of an inner-loop config, name -> value."""
        return {name: float(getattr(inner_loop, name)) for name in self.gain_names}

    def params(self, env: EnvConfig):
        """The nominal parameters for an env config: ``physics.params`` with every field that
        the env config has a field of the same name for (e.g. ``noise_std``) taken from it."""
        cls = self.physics.params
        names = [f.name for f in fields(cls)] if is_dataclass(cls) else []
        return cls(**{n: getattr(env, n) for n in names if hasattr(env, n)})

    def action_bounds(self, env: EnvConfig) -> tuple[list[float], list[float]]:
        """The reduced action's bounds ``(low, high)`` (the env clips to them): :attr:`action`
        read from the env config."""
        return self.action.of(env)

    def control_bounds(self, inner_loop: InnerLoopConfig) -> tuple[float, float]:
        """The bounds ``(low, high)`` of the inner loop's control input (the entry at
        ``physics.control_index``): :attr:`control` read from the inner-loop config; a command
        below ``low`` or above ``high`` is saturation, where the linear certificate does not
        apply."""
        low, high = self.control.of(inner_loop)
        return float(low[0]), float(high[0])

    def make_reduced_env(self, env: EnvConfig, num_envs: int, *, cost_margin: float,
                         seed: int, device="cpu", params=None, param_sampler=None) -> EnvBase:
        """The reduced-order env: :class:`~cascade_rl.envs.plant_env.ReducedEnv` of the
        physics, clipped to :meth:`action_bounds`, with the nominal :meth:`params` (or
        ``params``, per env) and an optional per-episode ``param_sampler``."""
        low, high = self.action_bounds(env)
        return ReducedEnv(self.physics, torch.tensor(low), torch.tensor(high),
                          params=self.params(env) if params is None else params,
                          param_sampler=param_sampler, task=self.task.goal,
                          batch_size=[num_envs], device=device, max_steps=env.max_steps,
                          cost_margin=cost_margin, seed=seed)

    def reduced_action_spec(self, env: EnvConfig, batch_size, device=None) -> Bounded:
        """The reduced action's spec ``[*batch_size, n_a]`` from :meth:`action_bounds`: what a
        closed loop's inner loop clips the policy's action to (its action spec)."""
        low, high = (torch.tensor(b, device=device) for b in self.action_bounds(env))
        return Bounded(low.expand(*batch_size, -1).clone(), high.expand(*batch_size, -1).clone(),
                       device=device)

    def plant_input_bounds(self, env: EnvConfig, inner_loop: InnerLoopConfig, params):
        """The full plant's input bounds ``(low, high)``: :meth:`control_bounds` at
        ``physics.control_index``, the reduced action's other entries' bounds plus
        ``physics.input_offset(params)`` at the others (``[n_u]``, or ``[*B, n_u]`` for
        per-env offsets)."""
        p = self.physics
        a_low, a_high = self.action_bounds(env)
        c_low, c_high = self.control_bounds(inner_loop)
        feed = [i for i in range(len(a_high)) if i != p.reference_index]
        n_u = len(feed) + 1
        offset = 0.0 if p.input_offset is None else p.input_offset(params)
        if isinstance(offset, torch.Tensor) and offset.ndim:  # per env
            offset = offset.unsqueeze(-1)
            lows, highs, k = [], [], iter(feed)
            for i in range(n_u):
                if i == p.control_index:
                    lows.append(torch.full_like(offset, c_low))
                    highs.append(torch.full_like(offset, c_high))
                else:
                    j = next(k)
                    lows.append(offset + a_low[j])
                    highs.append(offset + a_high[j])
            return torch.cat(lows, -1), torch.cat(highs, -1)
        offset = float(offset)
        low, high, k = [], [], iter(feed)
        for i in range(n_u):
            if i == p.control_index:
                low.append(c_low)
                high.append(c_high)
            else:
                j = next(k)
                low.append(offset + a_low[j])
                high.append(offset + a_high[j])
        return torch.tensor(low), torch.tensor(high)

    def closed_loop_env(self, env: EnvConfig, inner_loop: InnerLoopConfig, batch_size,
                        gains: Mapping[str, torch.Tensor], *, seed: int, device="cpu",
                        deployment: Deployment | None = None) -> ClosedLoopEnv:
        """The closed-loop full-order env with per-env ``gains`` (name -> ``[*B]``) and the
        true cost (no training margin), on the nominal plant or on a ``deployment``.

        The inner loop (:meth:`controller`, :meth:`reference_filter`, the input offset) is
        designed from the NOMINAL :meth:`params`; the physics steps ``deployment.params``
        (its bounds included: the input offset of the deployed plant), behind
        :class:`~cascade_rl.transforms.ActuatorLag` (on ``physics.control_index``, ``dt``
        the nominal one), :class:`~cascade_rl.transforms.MeasurementDelay` and
        :class:`~cascade_rl.transforms.MeasurementNoise` (seeded ``seed + 1``) where the
        deployment has a lag, a delay or noise (the loop then reads
        ``"measured_inner_state"``). ``deployment=None`` (or a nominal one) is the nominal
        closed loop, bit for bit.
        """
        p = self.physics
        nominal = self.params(env)
        dep = deployment if deployment is not None else Deployment()
        true = nominal if dep.params is None else dep.params
        if not isinstance(true, type(nominal)):
            raise ValueError(f"deployment.params is a {type(true).__name__}, the plant "
                             f"{self.name!r} steps {type(nominal).__name__}")
        low, high = self.plant_input_bounds(env, inner_loop, true)
        base = FullEnv(p, low, high, params=true, task=self.task.goal, batch_size=batch_size,
                       device=device, max_steps=env.max_steps, cost_margin=0.0, seed=seed)
        check_gain_shapes(gains, base.batch_size)
        law = self.controller({k: torch.as_tensor(v, device=base.device) for k, v in
                               gains.items()}, nominal, inner_loop)
        measured = dep.has_delay or dep.has_noise
        offset = 0.0 if p.input_offset is None else p.input_offset(nominal)
        loop = InnerLoop(law, self.reduced_action_spec(env, base.batch_size, base.device),
                         reference_index=[p.reference_index], control_index=[p.control_index],
                         tracked_index=list(law.tracked_index),
                         feedthrough_offset=float(offset), controller_keys=list(law.inputs),
                         inner_state_key=MEASURED_INNER_STATE if measured else INNER_STATE)
        actuator, measurement = [], []
        if dep.has_lag:
            actuator.append(ActuatorLag(p.control_index, time_constant=dep.actuator_lag,
                                        dt=float(nominal.dt)))
        if dep.has_delay:
            measurement.append(MeasurementDelay(dep.measurement_delay, size=p.inner_dim))
        if dep.has_noise:
            std = dep.measurement_noise
            if std.ndim <= len(base.batch_size):  # [*B] -> [*B, 1]
                std = std.unsqueeze(-1) if std.ndim else std
            measurement.append(MeasurementNoise(
                std, size=p.inner_dim, seed=int(seed) + 1,
                in_key=MEASURED_INNER_STATE if dep.has_delay else INNER_STATE))
        flt = self.reference_filter(nominal, inner_loop)
        return ClosedLoopEnv(base, loop.to(base.device), flt, actuator=actuator,
                             measurement=[m.to(base.device) for m in measurement])

    def closed_loop_from_values(self, batch_size, gains: Mapping, *, seed=None, device="cpu",
                                deployment: Deployment | None = None,
                                **config) -> ClosedLoopEnv:
        """:meth:`closed_loop_env` from config values by field name (``max_steps=40``,
        ``noise_std=0.1``, an inner-loop field ...; the schemas' defaults otherwise): what the
        plants' ``make_closed_loop_env(batch_size, gain, gain, **config)`` call.

        Raises:
            ValueError: a name that is no field of either config schema, or a value out of
                its range (a ``ConfigError`` naming ``env.<field>``/``inner_loop.<field>``).
        """
        env_names = {f.name for f in fields(self.env_config)}
        loop_names = {f.name for f in fields(self.inner_loop_config)}
        unknown = sorted(set(config) - env_names - loop_names)
        if unknown:
            raise ValueError(f"unknown {self.name} config field(s) {unknown}: allowed "
                             f"{sorted((env_names | loop_names) - {'plant'})}")
        env = self.env_config(**{k: v for k, v in config.items() if k in env_names})
        loop = self.inner_loop_config(**{k: v for k, v in config.items() if k in loop_names})
        env.check("env")
        loop.check("inner_loop")  # its bounded fields (the gains: the controller checks them)
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        return self.closed_loop_env(env, loop, batch_size, gains, seed=seed, device=device,
                                    deployment=deployment)

    def settings(self, env: EnvConfig, inner_loop: InnerLoopConfig) -> dict:
        """The plant's entries of the ``"settings"`` block of ``transfer``/``sweep`` JSON: the
        nominal parameters (but ``noise_std``, which the block has), the plant's own env
        config fields, ``cost_margin`` 0 (the closed loop's), the inner loop's fields but the
        gains."""
        params = self.params(env)
        out = {f.name: as_decimal(getattr(params, f.name)) for f in fields(params)
               if f.name != "noise_std" and getattr(params, f.name).ndim == 0}
        base = {f.name for f in fields(EnvConfig)}
        out.update({f.name: _plain(getattr(env, f.name)) for f in fields(env)
                    if f.name not in base})
        out["cost_margin"] = 0.0
        out.update({f.name: _plain(getattr(inner_loop, f.name)) for f in fields(inner_loop)
                    if f.name not in self.gain_names})
        return out

    def certificate(self, gains: Mapping[str, torch.Tensor], *, env: EnvConfig,
                    inner_loop: InnerLoopConfig, margin: float) -> ContractionCertificate:
        """Lyapunov certificate of the inner loop's linear error dynamics, per gain ``[G]``."""
        A, B = self.safety.error_dynamics(gains, env, inner_loop)
        return lyapunov_certificate(A, B, margin=margin)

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

    def policy_bounds(self, env: EnvConfig, output_bound=None, output_low=None, *,
                      plant_bound: bool = False) -> tuple[list[float], list[float]]:
        """The policy's own action bounds: :meth:`action_bounds` tightened entry by entry to
        ``[-output_low, output_bound]`` (``actor.output_bound``, ``actor.output_low``; ``None``:
        with ``plant_bound`` the task's ``policy_bound``/``policy_low`` where it declares them,
        else the env's; ``output_low`` ``None``: symmetric).

        Raises:
            ConfigError: ``output_bound`` does not have one entry per action entry.
        """
        low, high = self.action_bounds(env)
        if output_bound is None and plant_bound and self.task.policy_bound is not None:
            output_bound, output_low = self.task.policy_bound, self.task.policy_low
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
        ``physics.reference_index`` of :meth:`action_bounds`; the policy's output is clipped to
        them, each side on its own)."""
        low, high = self.action_bounds(env)
        i = self.physics.reference_index
        return float(low[i]), float(high[i])

    def network_kwargs(self) -> dict:
        """Observation size and scaling for :func:`~cascade_rl.policy.network.make_actor` and
        ``make_critic``: the task's scaling, or none (loc 0, scale 1; not the networks' own
        default, which is the quadrotor's)."""
        n, task = self.physics.outer_dim, self.task
        return {"obs_dim": n,
                "obs_loc": [0.0] * n if task.obs_loc is None else list(task.obs_loc),
                "obs_scale": [1.0] * n if task.obs_scale is None else list(task.obs_scale)}


def _plain(value):
    """A config value as JSON takes it (floats as floats)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return value
    return float(value) if isinstance(value, float) else value
