"""A DC motor as a cascade plant, written outside cascade_rl against its public API only.

The outer loop is the shaft speed ``w`` (rad/s); the inner state is the armature current ``i``
(A), which the outer policy commands as a reference ``i*``. The motor (``docs/new_plant.md``)::

    J w_dot = K_t i - b w                 L i_dot = V - R i - K_e w   (back-EMF K_e w)

discretised with explicit Euler at ``dt``; the outer update takes the current as an argument,
so the reduced model (``i = i*``) and the full model share one function (Assumption 2). The
inner loop is a PI current law with back-EMF feed-forward, ``V = K_e w + k_p e + k_i q`` with
``e = i* - i`` and ``q <- q + dt e``: with the feed-forward, the current's error dynamics do not
depend on the speed, which is what the certificate needs (Assumption 1 holds for the loop).

Task: reach the speed ``w_goal`` = 10 rad/s from rest or a slow spin, never exceeding
``w_max`` = 12 rad/s (cost ``1{w > 12 - margin}``).

Selected by config alone: ``env.plant=dc_motor_plant.DCMotorPlant`` (this folder on
``PYTHONPATH``) and its Hydra group file ``conf/env/dc_motor.yaml`` (this folder's ``conf`` on
Hydra's search path)::

    PYTHONPATH=examples/dc_motor python -m cascade_rl.train \\
        hydra.searchpath=[file://examples/dc_motor/conf] env=dc_motor actor=full_range
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
from torchrl.data import Bounded

from cascade_rl.config.checks import check_range
from cascade_rl.envs import (
    INNER_STATE,
    OUTER_STATE,
    CascadeEnvBase,
    ClosedLoopEnv,
    check_gain_shapes,
)
from cascade_rl.plants import CascadePlant, EnvConfig, GainAxis, InnerLoopConfig, PlantLabels
from cascade_rl.safety import lipschitz_tv, lyapunov_certificate
from cascade_rl.transforms import InnerLoop, PIController

__all__ = ["DCMotorPlant", "DCMotorEnvConfig", "DCMotorInnerLoopConfig", "MotorParams",
           "ReducedMotorEnv", "FullMotorEnv", "make_closed_loop_env", "error_dynamics",
           "BackEMFPIController", "outer_step", "inner_step", "reward", "cost",
           "sample_initial_state"]


# ------------------------------------------------------------------------------------ physics
@dataclass
class MotorParams:
    """Motor parameters (SI units); each field a float or a tensor broadcastable to the batch."""

    inertia: float | torch.Tensor = 0.01        # J, kg m^2
    friction: float | torch.Tensor = 0.001      # b, N m s
    torque_constant: float | torch.Tensor = 0.05  # K_t, N m / A
    emf_constant: float | torch.Tensor = 0.05   # K_e, V s / rad
    resistance: float | torch.Tensor = 1.0      # R, ohm
    inductance: float | torch.Tensor = 0.5      # L, H
    dt: float | torch.Tensor = 0.05             # s
    noise_std: float | torch.Tensor = 0.0       # rad/s per step on the speed update

    def __post_init__(self):
        for f in fields(self):
            setattr(self, f.name, torch.as_tensor(getattr(self, f.name),
                                                  dtype=torch.get_default_dtype()))

    def to(self, device) -> MotorParams:
        return MotorParams(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})


W_GOAL, W_MAX, GOAL_RADIUS = 10.0, 12.0, 0.5


def outer_step(speed, current, p: MotorParams, noise=None):
    """``w_{t+1} = w_t + dt (K_t i_t - b w_t) / J`` (+ noise); ``[*B, 1]`` each."""
    nxt = speed + p.dt * (p.torque_constant * current - p.friction * speed) / p.inertia
    return nxt if noise is None else nxt + p.noise_std * noise


def inner_step(current, voltage, speed, p: MotorParams):
    """``i_{t+1} = i_t + dt (V_t - R i_t - K_e w_t) / L``; ``[*B, 1]`` each."""
    emf = p.emf_constant * speed
    return current + p.dt * (voltage - p.resistance * current - emf) / p.inductance


def reward(speed):
    err = speed - W_GOAL
    return -(err**2) / 100.0 + 10.0 * (err.abs() < GOAL_RADIUS).to(speed.dtype)


def cost(speed, margin: float = 0.0):
    return (speed > W_MAX - margin).to(speed.dtype)


def sample_initial_state(shape, generator=None, device=None):
    """``w_0 ~ U(0, 5)`` rad/s, ``[*shape, 1]``."""
    return 5.0 * torch.rand((*tuple(shape), 1), generator=generator, device=device)


# ---------------------------------------------------------------------------------------- envs
def reduced_action_spec(batch_size, current_max: float, device=None) -> Bounded:
    high = torch.tensor([float(current_max)], device=device).expand(*batch_size, 1)
    return Bounded(-high.clone(), high.clone(), device=device)


class _MotorEnv(CascadeEnvBase):
    def _sample_state(self, shape):
        return {OUTER_STATE: sample_initial_state(shape, self.rng, self.device)}

    def _reward_cost(self, next_state):
        w = next_state[OUTER_STATE]
        return reward(w), cost(w, self.cost_margin)


class ReducedMotorEnv(_MotorEnv):
    """Reduced model: the current reference ``i*`` (A) drives the speed directly."""

    def __init__(self, *, batch_size=1, device="cpu", params=None, max_steps=100,
                 current_max=2.0, cost_margin=0.0, seed=None):
        spec = reduced_action_spec((), current_max)
        super().__init__({OUTER_STATE: 1}, spec.space.low, spec.space.high,
                         params=params or MotorParams(), cost_margin=cost_margin,
                         batch_size=batch_size, device=device, max_steps=max_steps, seed=seed)

    def _transition(self, state, action):
        w = state[OUTER_STATE]
        return {OUTER_STATE: outer_step(w, action, self.params, self._noise(w.shape[:-1], 1))}


class FullMotorEnv(_MotorEnv):
    """Full model: the armature voltage ``V`` (clipped to ``|V| <= voltage_max``) is the input."""

    def __init__(self, *, batch_size=1, device="cpu", params=None, max_steps=100,
                 voltage_max=24.0, cost_margin=0.0, seed=None):
        v = float(voltage_max)
        super().__init__({OUTER_STATE: 1, INNER_STATE: 1}, torch.tensor([-v]), torch.tensor([v]),
                         params=params or MotorParams(), cost_margin=cost_margin,
                         batch_size=batch_size, device=device, max_steps=max_steps, seed=seed)

    def _sample_state(self, shape):
        return {**super()._sample_state(shape),
                INNER_STATE: torch.zeros((*shape, 1), device=self.device)}

    def _transition(self, state, action):
        w, i = state[OUTER_STATE], state[INNER_STATE]
        return {OUTER_STATE: outer_step(w, i, self.params, self._noise(w.shape[:-1], 1)),
                INNER_STATE: inner_step(i, action, w, self.params)}


class BackEMFPIController(PIController):
    """:class:`~cascade_rl.transforms.PIController` plus the back-EMF feed-forward ``K_e w``
    (the speed comes from the env's ``"outer_state"``, a controller key of the loop)."""

    def __init__(self, k_p, k_i, *, dt, emf_constant):
        super().__init__(k_p, k_i, dt=dt, tracked_index=[0])
        self.emf_constant = float(emf_constant)

    def forward(self, reference, inner_state, q_prev, outer_state):
        u, q = super().forward(reference, inner_state, q_prev)
        return u + self.emf_constant * outer_state, q


def make_closed_loop_env(batch_size, k_p, k_i, *, params=None, device="cpu", max_steps=100,
                         current_max=2.0, voltage_max=24.0, seed=None) -> ClosedLoopEnv:
    """The full motor behind the PI current loop; its action spec is the reduced env's."""
    params = params or MotorParams()
    base = FullMotorEnv(batch_size=batch_size, device=device, params=params,
                        max_steps=max_steps, voltage_max=voltage_max, seed=seed)
    check_gain_shapes({"k_p": k_p, "k_i": k_i}, base.batch_size)
    law = BackEMFPIController(torch.as_tensor(k_p, device=base.device),
                              torch.as_tensor(k_i, device=base.device), dt=float(params.dt),
                              emf_constant=float(params.emf_constant))
    loop = InnerLoop(law, reduced_action_spec(base.batch_size, current_max, base.device),
                     reference_index=[0], control_index=[0], tracked_index=[0],
                     controller_keys=[OUTER_STATE]).to(base.device)
    return ClosedLoopEnv(base, loop)


# -------------------------------------------------------------------------------------- config
@dataclass
class DCMotorEnvConfig(EnvConfig):
    """``env`` of ``conf/env/dc_motor.yaml``; ``cost_margin`` in rad/s."""

    plant: str = "dc_motor_plant.DCMotorPlant"
    max_steps: int = 100
    current_max: float = 2.0

    def check(self, p: str) -> None:
        super().check(p)
        check_range(f"{p}.cost_margin", self.cost_margin, 0, W_MAX)
        check_range(f"{p}.current_max", self.current_max, 0, 100, lo_open=True)


@dataclass
class DCMotorInnerLoopConfig(InnerLoopConfig):
    """``inner_loop``: PI current gains (V/A and V/(A s)) and the voltage limit (V)."""

    k_p: float = 5.0
    k_i: float = 20.0
    voltage_max: float = 24.0

    def check(self, p: str, plant=None) -> None:
        super().check(p, plant)
        check_range(f"{p}.voltage_max", self.voltage_max, 0, 1e38, lo_open=True)


# --------------------------------------------------------------------------------------- plant
def error_dynamics(k_p, k_i, p: MotorParams):
    """Exact current-error dynamics under the PI law with back-EMF feed-forward.

    With ``a = 1 - dt R / L``, ``c = dt / L`` and ``xi_t = [i_t - r_t, k_i q_{t-1} - R r_t]``
    (A, V): ``xi_{t+1} = A xi_t + B (r_{t+1} - r_t)`` with
    ``A = [[a - c (k_p + k_i dt), c], [-k_i dt, 1]]``, ``B = [-1, -R]``.
    """
    f64 = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    kp, ki = torch.broadcast_tensors(f64(k_p), f64(k_i))
    dt, r, ind = float(p.dt), float(p.resistance), float(p.inductance)
    a, c = 1.0 - dt * r / ind, dt / ind
    row0 = torch.stack([a - c * (kp + ki * dt), torch.full_like(kp, c)], -1)
    row1 = torch.stack([-ki * dt, torch.ones_like(kp)], -1)
    B = torch.stack([-torch.ones_like(kp), torch.full_like(kp, -r)], -1)
    return torch.stack([row0, row1], -2), B


class DCMotorPlant(CascadePlant):
    """The DC motor: speed outer loop, PI current inner loop."""

    name = "dc_motor"
    env_config = DCMotorEnvConfig
    inner_loop_config = DCMotorInnerLoopConfig
    gains = (GainAxis("k_p", r"$k_p$ (V/A)", 0.0, 1000.0),
             GainAxis("k_i", r"$k_i$ (V/(A s))", 0.0, 10000.0))
    labels = PlantLabels(tracking_title=r"mean tracking error $|i - i^*|$ (A)",
                         tracking_unit="A", cost_text="1{w > 12 rad/s}",
                         saturated_reason="voltage saturated (linear certificate does not apply)")
    obs_dim = 1
    reference_index = 0
    control_index = 0
    curriculum_anchor = (W_GOAL,)
    obs_loc = (5.0,)
    obs_scale = (5.0,)

    def _params(self, env) -> MotorParams:
        return MotorParams(noise_std=env.noise_std)

    def make_reduced_env(self, env, num_envs, *, cost_margin, seed, device="cpu"):
        return ReducedMotorEnv(batch_size=[num_envs], device=device, params=self._params(env),
                               max_steps=env.max_steps, current_max=env.current_max,
                               cost_margin=cost_margin, seed=seed)

    def make_closed_loop_env(self, env, inner_loop, batch_size, gains, *, seed, device="cpu"):
        return make_closed_loop_env(batch_size, gains["k_p"], gains["k_i"],
                                    params=self._params(env), device=device,
                                    max_steps=env.max_steps, current_max=env.current_max,
                                    voltage_max=inner_loop.voltage_max, seed=seed)

    def sample_initial_state(self, shape, generator=None, device=None):
        return sample_initial_state(shape, generator, device)

    def final_distance(self, outer):
        return (outer[..., 0] - W_GOAL).abs()

    def action_bounds(self, env):
        return [-float(env.current_max)], [float(env.current_max)]

    def control_bounds(self, inner_loop):
        return -float(inner_loop.voltage_max), float(inner_loop.voltage_max)

    def certificate(self, gains, *, env, inner_loop, margin):
        A, B = error_dynamics(gains["k_p"], gains["k_i"], self._params(env))
        return lyapunov_certificate(A, B, margin=margin)

    def initial_error_state(self, td, env, gains):
        # [i_0 - r_0, k_i q_{-1} - R r_0]: the current and the integrator start at zero
        space = env.action_spec.space
        ref0 = torch.clamp(td.get("action")[..., 0], space.low[..., 0], space.high[..., 0])
        k_i = env.inner_loop.gains["k_i"] if gains is None else torch.as_tensor(gains["k_i"])
        k_i = k_i.to(ref0)
        k_i = k_i.reshape(*k_i.shape, *([1] * (ref0.ndim - k_i.ndim)))
        q_prev = td.get("controller_state")[..., 0]
        current = td.get(INNER_STATE)[..., 0]
        r = float(MotorParams().resistance)
        return torch.stack([current - ref0, k_i * q_prev - r * ref0], -1).double()

    def lipschitz(self, env):
        # the current enters w_{t+1} = w_t + dt K_t i / J + noise: the mean moves K_t dt / J per A
        p = self._params(env)
        return lipschitz_tv(env.noise_std, float(p.torque_constant), float(p.dt),
                            float(p.inertia))

    def settings(self, env, inner_loop):
        p = self._params(env)
        return {"dt": float(p.dt), "current_max": float(env.current_max),
                "voltage_max": float(inner_loop.voltage_max), "cost_margin": 0.0,
                "resistance": float(p.resistance), "inductance": float(p.inductance)}

