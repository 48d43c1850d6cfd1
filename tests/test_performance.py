"""The fast paths are bit-identical to the plain expressions (benchmarks/, docs/performance.md)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

from cascade_rl.plants.quadrotor import physics as quad

ROOT = Path(__file__).resolve().parents[1]


def _reference_outer(state, thrust, pitch, p, noise=None):
    """The outer step written out column by column: the reference the vectorised physics must
    match."""
    dt, f = p.dt, thrust.squeeze(-1) / p.mass
    pitch = pitch.squeeze(-1)
    px, vx, pz, vz = state.unbind(-1)
    vx1 = vx + f * torch.sin(pitch) * dt
    vz1 = vz + (f * torch.cos(pitch) - p.gravity) * dt
    if noise is not None:
        vx1 = vx1 + p.noise_std * noise[..., 0]
        vz1 = vz1 + p.noise_std * noise[..., 1]
    return torch.stack((px + vx1 * dt, vx1, pz + vz1 * dt, vz1), dim=-1)


def _reference_inner(inner, moment, p):
    theta, theta_dot = inner.unbind(-1)
    theta_dot1 = theta_dot + moment.squeeze(-1) / p.inertia * p.dt
    return torch.stack((theta + theta_dot1 * p.dt, theta_dot1), dim=-1)


def _bits(x):
    return x.view(torch.int32 if x.dtype == torch.float32 else torch.int64)


@pytest.mark.parametrize("batch", [(1,), (257,), (3, 5)])
@pytest.mark.parametrize("per_env", [False, True])
@pytest.mark.parametrize("noise", [False, True])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_physics_bit_identical(batch, per_env, noise, dtype):
    g = torch.Generator().manual_seed(0)
    kw = {"noise_std": 0.3 if noise else 0.0}
    if per_env:
        kw.update(mass=torch.rand(batch, generator=g) + 0.5,
                  gravity=torch.rand(batch, generator=g) + 9,
                  inertia=torch.rand(batch, generator=g) * 0.1 + 0.01,
                  dt=torch.rand(batch, generator=g) * 0.1 + 0.01)
    p = quad.QuadrotorParams(**kw)
    s = (torch.randn(*batch, 4, generator=g) * 3).to(dtype)
    f, th = torch.rand(*batch, 1, generator=g) * 10 + 5, torch.randn(*batch, 1, generator=g)
    nz = torch.randn(*batch, 2, generator=g) if noise else None
    a, b = _reference_outer(s, f, th, p, nz), quad.outer_step(s, f, th, p, nz)
    assert a.dtype == b.dtype and a.shape == b.shape and torch.equal(_bits(a), _bits(b))
    inner, m = torch.randn(*batch, 2, generator=g).to(dtype), torch.randn(*batch, 1, generator=g)
    a, b = _reference_inner(inner, m, p), quad.inner_step(inner, m, p)
    assert a.dtype == b.dtype and torch.equal(_bits(a), _bits(b))


def test_physics_differentiable():
    p = quad.QuadrotorParams()
    s = torch.randn(6, 4, requires_grad=True)
    th = torch.randn(6, 1, requires_grad=True)
    f = torch.full((6, 1), 10.0)
    out = quad.outer_step(s, f, th, p)
    assert torch.equal(out, _reference_outer(s, f, th, p))
    ga = torch.autograd.grad(out.sum(), (s, th))
    gb = torch.autograd.grad(_reference_outer(s, f, th, p).sum(), (s, th))
    assert all(torch.equal(x, y) for x, y in zip(ga, gb))
    inner = torch.randn(6, 2, requires_grad=True)
    quad.inner_step(inner, torch.ones(6, 1), p).sum().backward()
    assert inner.grad is not None


def _benchmark(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("omega_n, zeta", [(6.0, 0.7), (2.0, 0.3)])
def test_plain_baseline_equals_package(omega_n, zeta):
    """The benchmark's plain closed-loop equations give the package's closed loop, bit for bit."""
    bench = _benchmark("env_throughput")
    assert bench.check_plain_equals_package(64, 60, omega_n, zeta) == 0.0


def _reference_records(env, policy, s0, plant, steps):
    """rollout_records as it was: lists, ``torch.stack`` and ``step_mdp`` each step."""
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    with torch.inference_mode(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset(TensorDict({"outer_state": s0}, env.batch_size))
        closed = "tracking_error" in env.observation_spec.keys()
        keys = ["cost", "reward"] + (["tracking_error", "plant_action"] if closed else [])
        rec = {k: [] for k in keys + ["reference"]}
        for _ in range(steps):
            td = env.step(policy(td))
            rec["reference"].append(td.get("action")[..., plant.physics.reference_index])
            for k in keys:
                v = td.get(("next", k))
                ctrl = plant.physics.control_index
                rec[k].append(v[..., ctrl] if k == "plant_action" else v[..., 0])
            final = td.get(("next", "outer_state"))
            td = step_mdp(td)
        out = {k: torch.stack(v, -1) for k, v in rec.items()}
        if closed:
            out["control"] = out.pop("plant_action")
        out["final"] = final
        return out


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("noise_std", [0.0, 0.05])
def test_rollout_records_bit_identical(closed, noise_std):
    """Preallocated records and the "next" entry as the next input give what lists + stack +
    step_mdp gave, bit for bit (reduced and closed loop, with and without process noise)."""
    from tensordict.nn import TensorDictModule

    from cascade_rl.evaluation.rollout import rollout_records
    from cascade_rl.plants import get_plant
    from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv, make_closed_loop_env

    plant = get_plant("quadrotor")
    net = torch.nn.Sequential(torch.nn.Linear(4, 2), torch.nn.Tanh())
    torch.manual_seed(0)
    policy = TensorDictModule(net, ["observation"], ["action"])
    s0 = plant.physics.sample_outer((3, 7), torch.Generator().manual_seed(3))

    def make():
        p = quad.QuadrotorParams(noise_std=noise_std)
        if closed:
            return make_closed_loop_env((3, 7), torch.tensor([2.0, 6.0, 9.0])[:, None].expand(3, 7),
                                        0.6, noise_std=noise_std, max_steps=40, seed=5)
        return ReducedQuadrotorEnv(batch_size=(3, 7), params=p, max_steps=40, seed=5)

    ref = _reference_records(make(), policy, s0, plant, 40)
    new = rollout_records(make(), policy, s0, plant=plant, steps=40)
    for k, v in ref.items():
        assert new[k].shape == v.shape and new[k].is_contiguous(), k
        assert torch.equal(_bits(new[k]), _bits(v)), k


def test_pd_gain_cache_follows_gain_changes():
    from cascade_rl.transforms import PDController

    pd = PDController(6.0, 0.5, inertia=0.02, position_index=[0], rate_index=[1])
    r, x, rd = torch.tensor([[0.1]]), torch.zeros(1, 2), torch.zeros(1, 1)
    first = pd(r, x, rd)
    assert torch.equal(pd(r, x, rd), first)  # cached
    pd.set_gains(omega_n=3.0)  # a new tensor
    assert torch.allclose(pd(r, x, rd), first / 4)
    with torch.no_grad():
        pd.omega_n.mul_(2)  # in place: the version counter moves
    assert torch.equal(pd(r, x, rd), first)
    with torch.inference_mode():
        assert torch.equal(pd(r, x, rd), first)
    assert torch.equal(pd(r, x, rd), first)  # the gains cached under inference_mode are normal
    out = pd(r.requires_grad_(), x, rd)
    out.sum().backward()
    assert r.grad is not None


def test_physics_float64_noise_promotes_like_before():
    p = quad.QuadrotorParams(noise_std=0.2)
    s, f, th = torch.randn(5, 4), torch.rand(5, 1) + 9, torch.randn(5, 1)
    noise = torch.randn(5, 2, dtype=torch.float64)
    a, b = _reference_outer(s, f, th, p, noise), quad.outer_step(s, f, th, p, noise)
    assert a.dtype == b.dtype == torch.float64 and torch.equal(_bits(a), _bits(b))
