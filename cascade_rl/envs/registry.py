"""Plant registry: what ``train``, ``transfer``, ``sweep`` and ``report`` need to know of a plant.

Every entry point looks its plant up by ``env.name`` (``conf/env/*.yaml``) and asks the
:class:`PlantSpec` for its envs, initial states, goal, actor bounds and observation scaling,
inner-loop gains (names, default grid, the values in the configs), the reference and control
entries of the actions, and the Theorem-1 terms that depend on the plant (the contraction
certificate of the inner loop's error dynamics, the initial error state, the Lipschitz
constant). Two plants are registered:

============  ============================================  =====================  ==============
name          inner loop                                    gains (grid axes)      docs
============  ============================================  =====================  ==============
quadrotor     PD pitch loop + reference-rate filter          ``omega_n``, ``zeta``  SPEC, envs.md
motor_cart    PI force loop (integrator in the tensordict)   ``k_p``, ``k_i``       motor_cart.md
============  ============================================  =====================  ==============

A new plant subclasses :class:`PlantSpec` and calls :func:`register_plant`; the configs then
select it with ``env.name``.

Examples:
    >>> get_plant("motor_cart").gain_names
    ('k_p', 'k_i')
    >>> sorted(PLANTS)
    ['motor_cart', 'quadrotor']
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchrl.envs import EnvBase

from cascade_rl.plants import motor_cart as cart
from cascade_rl.plants import quadrotor as quad
from cascade_rl.safety import ContractionCertificate, analytic_alpha_beta, lipschitz_tv
from cascade_rl.safety.bound import lyapunov_certificate

__all__ = ["PlantSpec", "QuadrotorPlant", "MotorCartPlant", "PLANTS", "get_plant",
           "register_plant"]


class PlantSpec:
    """One cascade plant as the entry points see it (override every method).

    Attributes:
        name (str): the ``env.name`` that selects it.
        obs_dim (int): size of the outer state ``"observation"``.
        gain_names (tuple of str): the two inner-loop gains, in grid order (x axis, y axis of
            the heatmaps); also the keys of a grid row and of the ``inner_loop`` config.
        gain_labels (tuple of str): axis labels of the heatmaps (matplotlib mathtext).
        reference_index (int): entry of the reduced action that is the inner reference.
        control_index (int): entry of the plant action driven by the inner loop.
        tracking_title (str): title of the tracking-error heatmap; ``tracking_unit`` its unit.
        saturation_key (str): grid-row key flagging a saturated control input.
        saturated_reason (str): why the analytic bound is vacuous where it saturates.
        cost_text (str): the true cost, for messages.
        curriculum_anchor (tuple of float): default curriculum anchor (outer state).
    """

    name: str
    obs_dim: int
    gain_names: tuple[str, str]
    gain_labels: tuple[str, str]
    reference_index: int
    control_index: int
    tracking_title: str
    tracking_unit: str
    saturation_key: str
    saturated_reason: str
    cost_text: str
    curriculum_anchor: tuple[float, ...]

    # ------------------------------------------------------------------------------- envs
    def make_reduced_env(self, env, num_envs: int, *, cost_margin: float, seed: int,
                         device="cpu") -> EnvBase:
        """The reduced-order env of ``env`` (an :class:`~cascade_rl.config.EnvConfig`)."""
        raise NotImplementedError

    def make_closed_loop_env(self, batch_size, gain_1: torch.Tensor, gain_2: torch.Tensor, *,
                             env, inner_loop, seed: int, device="cpu") -> EnvBase:
        """The closed-loop full-order env with per-env gains ``[*B]`` and the true cost."""
        raise NotImplementedError

    def sample_initial_state(self, shape, generator=None, device=None) -> torch.Tensor:
        """Outer initial states ``[*shape, obs_dim]`` (training and evaluation)."""
        raise NotImplementedError

    def final_distance(self, final: torch.Tensor) -> torch.Tensor:
        """Distance of outer states ``[*B, obs_dim]`` to the goal, ``[*B]`` (m)."""
        raise NotImplementedError

    # ----------------------------------------------------------------------------- models
    def actor_spec(self, env, actor) -> dict:
        """:func:`~cascade_rl.models.make_actor` keyword arguments: bounds and scaling."""
        raise NotImplementedError

    def critic_kwargs(self) -> dict:
        """Extra :func:`~cascade_rl.models.make_critic` keyword arguments (scaling)."""
        return {}

    # ------------------------------------------------------------------------------ gains
    def gains(self, inner_loop) -> tuple[float, float]:
        """The gain pair of an :class:`~cascade_rl.config.InnerLoopConfig`."""
        return tuple(float(getattr(inner_loop, k)) for k in self.gain_names)

    def grid(self, sweep) -> tuple[list[float], list[float]]:
        """The two gain lists of a :class:`~cascade_rl.config.SweepConfig`."""
        return tuple(list(getattr(sweep, k)) for k in self.gain_names)

    # ------------------------------------------------------------------------ bound terms
    def reference_bound(self, env) -> float:
        """The env's bound of the inner reference (the policy's output is clipped to it)."""
        raise NotImplementedError

    def control_limit(self, inner_loop) -> float:
        """The plant's bound of the inner loop's control input (saturation above it)."""
        raise NotImplementedError

    def certificate(self, gain_1: torch.Tensor, gain_2: torch.Tensor, *, env, inner_loop,
                    margin: float) -> ContractionCertificate:
        """Lyapunov certificate of the inner loop's linear error dynamics, per gain ``[G]``."""
        raise NotImplementedError

    def initial_error_state(self, td, env, gain_1: torch.Tensor | None,
                            gain_2: torch.Tensor | None) -> torch.Tensor:
        """The error state ``xi_0`` ``[*B, n]`` (float64) of the certificate, from the first
        step's tensordict of a closed-loop rollout (gains ``[G]`` for a ``[G, N]`` batch;
        ``None``: the env's own)."""
        raise NotImplementedError

    def lipschitz(self, env) -> torch.Tensor:
        """TV Lipschitz constant of the reduced kernel per unit of tracking error."""
        raise NotImplementedError

    def settings(self, env, inner_loop) -> dict:
        """Plant-specific entries of the ``"settings"`` block of ``transfer``/``sweep`` JSON."""
        raise NotImplementedError


def _check_gain_shapes(names: Sequence[str], values, batch: torch.Size) -> None:
    for name, value in zip(names, values):
        shape = torch.as_tensor(value).shape
        try:
            ok = torch.broadcast_shapes(shape, batch) == batch
        except RuntimeError:
            ok = False
        if not ok:
            raise ValueError(f"{name} of shape {tuple(shape)} does not broadcast to the batch "
                             f"shape {tuple(batch)}")


class QuadrotorPlant(PlantSpec):
    """The planar quadrotor of SPEC §1-§6 (PD pitch loop with the reference-rate filter)."""

    name = "quadrotor"
    obs_dim = 4
    gain_names = ("omega_n", "zeta")
    gain_labels = (r"$\omega_n$ (rad/s)", r"$\zeta$")
    reference_index = 1
    control_index = 1
    tracking_title = r"mean tracking error $|\theta - \theta^*|$ (rad)"
    tracking_unit = "rad"
    saturation_key = "moment_saturated"
    saturated_reason = "pitch moment saturated (linear certificate does not apply)"
    cost_text = "1{p_x > 9}"
    curriculum_anchor = (8.925, 0.0, 9.0, 0.0)

    def make_reduced_env(self, env, num_envs, *, cost_margin, seed, device="cpu"):
        from cascade_rl.envs.quadrotor import ReducedQuadrotorEnv

        return ReducedQuadrotorEnv(
            batch_size=[num_envs], device=device,
            params=quad.QuadrotorParams(noise_std=env.noise_std), max_steps=env.max_steps,
            dF_max=env.dF_max, theta_max=env.theta_max, cost_margin=cost_margin, seed=seed,
        )

    def make_closed_loop_env(self, batch_size, gain_1, gain_2, *, env, inner_loop, seed,
                             device="cpu"):
        from cascade_rl.envs.closed_loop import make_closed_loop_env

        return make_closed_loop_env(
            batch_size, gain_1, gain_2, device=device,
            params=quad.QuadrotorParams(noise_std=env.noise_std), max_steps=env.max_steps,
            dF_max=env.dF_max, theta_max=env.theta_max, moment_max=inner_loop.moment_max,
            time_constant=inner_loop.time_constant, reset_mode=inner_loop.reset_mode,
            cost_margin=0.0, seed=seed,
        )

    def sample_initial_state(self, shape, generator=None, device=None):
        return quad.sample_initial_state(shape, generator, device)

    def final_distance(self, final):
        task = quad.QuadrotorTask()
        return torch.hypot(final[..., 0] - task.goal_x, final[..., 2] - task.goal_z)

    def actor_spec(self, env, actor):
        df, theta = min(actor.dF_bound, env.dF_max), min(actor.theta_bound, env.theta_max)
        return {"action_low": [-df, -theta], "action_high": [df, theta]}

    def reference_bound(self, env):
        return env.theta_max

    def control_limit(self, inner_loop):
        return inner_loop.moment_max

    def certificate(self, gain_1, gain_2, *, env, inner_loop, margin):
        dt = float(quad.QuadrotorParams().dt)
        return analytic_alpha_beta(_f64(gain_1), _f64(gain_2), dt, inner_loop.time_constant,
                                   margin=margin)

    def initial_error_state(self, td, env, gain_1, gain_2):
        # [theta_0 - theta*_0, theta_dot_0, q_0]: the rate and the filter start at zero
        inner, high = td.get("inner_state"), env.action_spec.space.high[..., 1]
        ref0 = torch.clamp(td.get("action")[..., 1], -high, high)
        rate0 = td.get(("next", "reference_rate"))[..., 0]
        return torch.stack([inner[..., 0] - ref0, inner[..., 1], rate0], -1).double()

    def lipschitz(self, env):
        params = quad.QuadrotorParams()
        return lipschitz_tv(env.noise_std, float(params.hover_thrust) + env.dF_max,
                            float(params.dt), float(params.mass))

    def settings(self, env, inner_loop):
        params = quad.QuadrotorParams()
        return {
            "dt": _f32(params.dt), "dF_max": float(env.dF_max), "theta_max": float(env.theta_max),
            "F_max": _f32(params.hover_thrust) + float(env.dF_max), "cost_margin": 0.0,
            "time_constant": float(inner_loop.time_constant), "reset_mode": inner_loop.reset_mode,
            "moment_max": float(inner_loop.moment_max),
        }


class MotorCartPlant(PlantSpec):
    """The motor-driven cart of ``docs/motor_cart.md`` (PI force loop, no rate filter)."""

    name = "motor_cart"
    obs_dim = 2
    gain_names = ("k_p", "k_i")
    gain_labels = (r"$k_p$", r"$k_i$ (1/s)")
    reference_index = 0
    control_index = 0
    tracking_title = r"mean tracking error $|f - f^*|$ (N)"
    tracking_unit = "N"
    saturation_key = "command_saturated"
    saturated_reason = "motor command saturated (linear certificate does not apply)"
    cost_text = "1{x > 1}"
    #: start at the goal with no speed (the goal ball [0.7, 0.9] m is inside the safe set)
    curriculum_anchor = (0.8, 0.0)
    #: fixed observation scaling of the networks: centre and spread of the track
    obs_loc = (-0.5, 0.0)
    obs_scale = (1.0, 1.0)

    def _params(self, env) -> cart.MotorCartParams:
        return cart.MotorCartParams(noise_std=env.noise_std,
                                    motor_time_constant=env.motor_time_constant)

    def make_reduced_env(self, env, num_envs, *, cost_margin, seed, device="cpu"):
        from cascade_rl.envs.motor_cart import ReducedMotorCartEnv

        return ReducedMotorCartEnv(batch_size=[num_envs], device=device,
                                   params=self._params(env), max_steps=env.max_steps,
                                   force_max=env.force_max, cost_margin=cost_margin, seed=seed)

    def make_closed_loop_env(self, batch_size, gain_1, gain_2, *, env, inner_loop, seed,
                             device="cpu"):
        from cascade_rl.envs.motor_cart import make_motor_cart_closed_loop_env

        return make_motor_cart_closed_loop_env(
            batch_size, gain_1, gain_2, device=device, params=self._params(env),
            max_steps=env.max_steps, force_max=env.force_max,
            command_max=inner_loop.command_max, cost_margin=0.0, seed=seed,
        )

    def sample_initial_state(self, shape, generator=None, device=None):
        return cart.sample_initial_state(shape, generator, device)

    def final_distance(self, final):
        return (final[..., 0] - cart.MotorCartTask().goal_x).abs()

    def actor_spec(self, env, actor):
        return {"action_low": [-float(env.force_max)], "action_high": [float(env.force_max)],
                **self.critic_kwargs()}

    def critic_kwargs(self):
        return {"obs_dim": self.obs_dim, "obs_loc": list(self.obs_loc),
                "obs_scale": list(self.obs_scale)}

    def reference_bound(self, env):
        return env.force_max

    def control_limit(self, inner_loop):
        return inner_loop.command_max

    def certificate(self, gain_1, gain_2, *, env, inner_loop, margin):
        params = self._params(env)
        A, B = cart.error_dynamics(_f64(gain_1), _f64(gain_2), float(params.dt),
                                   float(params.motor_time_constant))
        return lyapunov_certificate(A, B, margin=margin)

    def initial_error_state(self, td, env, gain_1, gain_2):
        # [f_0 - f*_0, k_i q_{-1} - f*_0] (N): the force and the integrator start at zero
        high = env.action_spec.space.high[..., 0]
        ref0 = torch.clamp(td.get("action")[..., 0], -high, high)
        if gain_2 is None:  # the gains of the env's own PI loop, [*B] or scalar
            k_i = env.transform.controller.k_i.to(ref0.dtype)
        else:  # [G] for a [G, N] batch
            k_i = torch.as_tensor(gain_2, dtype=ref0.dtype, device=ref0.device)
            k_i = k_i.reshape(*k_i.shape, *([1] * (ref0.ndim - k_i.ndim)))
        q_prev = td.get("controller_state")[..., 0]
        force = td.get("inner_state")[..., 0]
        return torch.stack([force - ref0, k_i * q_prev - ref0], -1).double()

    def lipschitz(self, env):
        # the force enters v_{t+1} = v_t + (f/m) dt + w: the mean moves dt/m per N
        params = self._params(env)
        return lipschitz_tv(env.noise_std, 1.0, float(params.dt), float(params.mass))

    def settings(self, env, inner_loop):
        params = self._params(env)
        return {
            "dt": _f32(params.dt), "mass": _f32(params.mass),
            "motor_time_constant": float(env.motor_time_constant),
            "force_max": float(env.force_max), "cost_margin": 0.0,
            "command_max": float(inner_loop.command_max),
        }


def _f64(x) -> torch.Tensor:
    """Gains as float64, exactly (a Python float is not rounded through float32 first)."""
    return torch.as_tensor(x, dtype=torch.float64)


def _f32(x) -> float:
    """A float32 parameter as the decimal it was written as."""
    return float(f"{float(x):.7g}")


PLANTS: dict[str, PlantSpec] = {}


def register_plant(spec: PlantSpec) -> PlantSpec:
    """Adds ``spec`` under ``spec.name`` (replacing any plant of that name); returns it."""
    PLANTS[spec.name] = spec
    return spec


def get_plant(name: str) -> PlantSpec:
    """The registered plant ``name``.

    Raises:
        ValueError: no plant of that name.
    """
    try:
        return PLANTS[name]
    except KeyError:
        raise ValueError(f"unknown plant {name!r}: registered {sorted(PLANTS)}") from None


register_plant(QuadrotorPlant())
register_plant(MotorCartPlant())
