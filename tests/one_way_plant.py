"""A one-way actuator plant for the tests, built with cascade_rl's public plant API only.

A tank filled by a pump that cannot run backwards: outer state the level ``h`` (m), inner state
the inflow ``q`` (m/s of level), which lags the pump command ``u`` with a first-order time
constant; the reduced model's action is the inflow reference ``q* in [0, q_max]`` and the pump
command is ``u in [0, u_max]``::

    h_{t+1} = h_t + dt q_t            q_{t+1} = a q_t + (1 - a) u_t,   a = exp(-dt / tau)

The outer update reads the pre-step inflow ``q_t`` (the reduced model passes ``q*_t``). The
inner loop is the stock PI law (``u = k_p (q* - q) + k_i z``), whose exact error dynamics are the
motor cart's (:func:`cascade_rl.plants.motor_cart.physics.error_dynamics`: the same first-order
lag). Selected as ``env.plant=one_way_plant.OneWayTankPlant`` (``tests/`` on ``sys.path``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from cascade_rl.envs import INNER_STATE, OUTER_STATE, CascadeEnvBase, ClosedLoopEnv
from cascade_rl.plants import CascadePlant, EnvConfig, GainAxis, InnerLoopConfig, PlantLabels
from cascade_rl.plants.motor_cart.physics import error_dynamics
from cascade_rl.plants.params import PlantParams
from cascade_rl.safety import lipschitz_tv, lyapunov_certificate
from cascade_rl.transforms import PIInnerLoop

H_GOAL, H_MAX = 0.5, 0.8


@dataclass
class TankParams(PlantParams):
    """``dt`` (s), pump lag ``tau`` (s), level noise (m per step)."""

    dt: float | torch.Tensor = 0.05
    tau: float | torch.Tensor = 0.1
    noise_std: float | torch.Tensor = 0.0


class _TankEnv(CascadeEnvBase):
    def _sample_state(self, shape):
        return {OUTER_STATE: 0.3 * torch.rand((*shape, 1), generator=self.rng,
                                              device=self.device)}

    def _reward_cost(self, next_state):
        h = next_state[OUTER_STATE]
        return -((h - H_GOAL) ** 2), (h > H_MAX - self.cost_margin).to(h.dtype)

    def _level(self, h, q):
        nxt = h + self.params.dt * q
        noise = self._noise(h.shape[:-1], 1)
        return nxt if noise is None else nxt + self.params.noise_std * noise


class ReducedTankEnv(_TankEnv):
    def __init__(self, q_max, **kwargs):
        super().__init__({OUTER_STATE: 1}, torch.tensor([0.0]), torch.tensor([float(q_max)]),
                         **kwargs)

    def _transition(self, state, action):
        return {OUTER_STATE: self._level(state[OUTER_STATE], action)}


class FullTankEnv(_TankEnv):
    def __init__(self, u_max, **kwargs):
        super().__init__({OUTER_STATE: 1, INNER_STATE: 1}, torch.tensor([0.0]),
                         torch.tensor([float(u_max)]), **kwargs)

    def _sample_state(self, shape):
        return {**super()._sample_state(shape),
                INNER_STATE: torch.zeros((*shape, 1), device=self.device)}

    def _transition(self, state, action):
        h, q = state[OUTER_STATE], state[INNER_STATE]
        a = torch.exp(-self.params.dt / self.params.tau)
        return {OUTER_STATE: self._level(h, q), INNER_STATE: a * q + (1 - a) * action}


@dataclass
class TankEnvConfig(EnvConfig):
    plant: str = "one_way_plant.OneWayTankPlant"
    max_steps: int = 40
    q_max: float = 1.0


@dataclass
class TankInnerLoopConfig(InnerLoopConfig):
    k_p: float = 1.5
    k_i: float = 4.0
    u_max: float = 2.0


class OneWayTankPlant(CascadePlant):
    """The tank: level outer loop, PI inflow loop, a pump with ``u in [0, u_max]``."""

    name = "one_way_tank"
    env_config = TankEnvConfig
    inner_loop_config = TankInnerLoopConfig
    gains = (GainAxis("k_p", r"$k_p$"), GainAxis("k_i", r"$k_i$ (1/s)"))
    labels = PlantLabels(tracking_title=r"mean tracking error $|q - q^*|$ (m/s)",
                         tracking_unit="m/s", cost_text="1{h > 0.8}",
                         saturated_reason="pump command saturated (linear certificate does "
                                          "not apply)")
    obs_dim = 1
    reference_index = 0
    control_index = 0
    curriculum_anchor = (H_GOAL,)

    def _params(self, env) -> TankParams:
        return TankParams(noise_std=env.noise_std)

    def make_reduced_env(self, env, num_envs, *, cost_margin, seed, device="cpu"):
        return ReducedTankEnv(env.q_max, params=self._params(env), cost_margin=cost_margin,
                              batch_size=[num_envs], device=device, max_steps=env.max_steps,
                              seed=seed)

    def make_closed_loop_env(self, env, inner_loop, batch_size, gains, *, seed, device="cpu"):
        params = self._params(env)
        base = FullTankEnv(inner_loop.u_max, params=params, batch_size=batch_size,
                           device=device, max_steps=env.max_steps, seed=seed)
        spec = ReducedTankEnv(env.q_max, batch_size=base.batch_size).action_spec.to(device)
        loop = PIInnerLoop(torch.as_tensor(gains["k_p"], device=device),
                           torch.as_tensor(gains["k_i"], device=device), spec,
                           dt=float(params.dt), reference_index=[0], control_index=[0],
                           tracked_index=[0])
        return ClosedLoopEnv(base, loop.to(device))

    def sample_initial_state(self, shape, generator=None, device=None):
        return 0.3 * torch.rand((*tuple(shape), 1), generator=generator, device=device)

    def final_distance(self, outer):
        return (outer[..., 0] - H_GOAL).abs()

    def action_bounds(self, env):
        return [0.0], [float(env.q_max)]

    def control_bounds(self, inner_loop):
        return 0.0, float(inner_loop.u_max)

    def certificate(self, gains, *, env, inner_loop, margin):
        p = self._params(env)
        A, B = error_dynamics(gains["k_p"], gains["k_i"], float(p.dt), float(p.tau))
        return lyapunov_certificate(A, B, margin=margin)

    def initial_error_state(self, td, env, gains):
        # [q_t - q*_t, k_i z_{t-1} - q*_t]: the cart's error state (no feed-forward)
        space = env.action_spec.space
        ref = torch.clamp(td.get("action")[..., 0], space.low[..., 0], space.high[..., 0])
        k_i = env.inner_loop.gains["k_i"] if gains is None else torch.as_tensor(gains["k_i"])
        k_i = k_i.to(ref)
        k_i = k_i.reshape(*k_i.shape, *([1] * (ref.ndim - k_i.ndim)))
        z = td.get("controller_state")[..., 0]
        return torch.stack([td.get(INNER_STATE)[..., 0] - ref, k_i * z - ref], -1).double()

    def lipschitz(self, env):
        return lipschitz_tv(env.noise_std, 1.0, float(self._params(env).dt), 1.0)

    def settings(self, env, inner_loop):
        return {"q_max": float(env.q_max), "u_max": float(inner_loop.u_max), "cost_margin": 0.0}
