"""The motor cart: physics, envs, the PI inner loop and its integrator, the cascade identity."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from cascade_rl.plants import get_plant
from cascade_rl.plants.motor_cart import (
    FullMotorCartEnv,
    ReducedMotorCartEnv,
    reduced_action_spec,
)
from cascade_rl.plants.motor_cart import make_closed_loop_env as make_motor_cart_closed_loop_env
from cascade_rl.plants.motor_cart import physics as cart
from cascade_rl.plants.quadrotor import make_closed_loop_env
from cascade_rl.safety.certificate import lyapunov_certificate
from cascade_rl.transforms import InnerLoop, PIController

DT, TAU, MASS = 0.05, 0.1, 1.0
ENV_MAKERS = {
    "reduced": lambda **kw: ReducedMotorCartEnv(**kw),
    "full": lambda **kw: FullMotorCartEnv(**kw),
    "closed_loop": lambda **kw: make_motor_cart_closed_loop_env(kw.pop("batch_size"), **kw),
}


@pytest.mark.parametrize("kind", list(ENV_MAKERS))
def test_check_env_specs_single_and_serial(kind):
    check_env_specs(ENV_MAKERS[kind](batch_size=[3], seed=0))
    serial = SerialEnv(2, lambda: ENV_MAKERS[kind](batch_size=[2], seed=0))
    check_env_specs(serial)
    td = serial.rollout(4)
    assert td.shape == (2, 2, 4)
    serial.close()


def test_closed_loop_presents_the_reduced_action_spec_and_keys():
    env = make_motor_cart_closed_loop_env(4, seed=0)
    assert env.action_spec == ReducedMotorCartEnv(batch_size=[4]).action_spec
    assert env.action_spec.shape == (4, 1)
    assert "controller_state" in env.observation_spec.keys()
    assert "controller_state" in env.state_spec.keys()
    # the quadrotor's stateless PD loop gets no controller-state key from the generalisation
    quad = make_closed_loop_env(2, seed=0)
    assert "controller_state" not in quad.observation_spec.keys()
    assert "controller_state" not in quad.state_spec.keys()


@pytest.mark.parametrize("noise_std", [0.0, 0.3])
def test_cascade_identity_is_exact(noise_std):
    """Full-order cart with f_t = f*_t: the same next outer state as the reduced cart, bit for bit
    (any motor command; with noise too, from the same seed)."""
    g = torch.Generator().manual_seed(1)
    n, steps = 16, 30
    params = cart.MotorCartParams(noise_std=noise_std)
    reduced = ReducedMotorCartEnv(batch_size=[n], params=params, seed=3)
    full = FullMotorCartEnv(batch_size=[n], params=params, seed=3)
    obs = cart.sample_initial_state((n,), g)
    for _ in range(steps):
        ref = (torch.rand(n, 1, generator=g) - 0.5) * 4  # f* in [-2, 2] N
        command = (torch.rand(n, 1, generator=g) - 0.5) * 20
        r = reduced.step(TensorDict({"outer_state": obs, "action": ref,
                                     "step_count": torch.zeros(n, 1, dtype=torch.int64)}, [n]))
        f = full.step(TensorDict({"outer_state": obs, "inner_state": ref.clone(),
                                  "action": command,
                                  "step_count": torch.zeros(n, 1, dtype=torch.int64)}, [n]))
        assert torch.equal(r["next", "outer_state"], f["next", "outer_state"])
        assert torch.equal(r["next", "reward"], f["next", "reward"])
        assert torch.equal(r["next", "cost"], f["next", "cost"])
        obs = r["next", "outer_state"]


def test_physics_functions():
    p = cart.MotorCartParams()
    s = torch.tensor([[0.5, -0.2]])
    nxt = cart.outer_step(s, torch.tensor([[1.5]]), p)
    v1 = -0.2 + 1.5 / MASS * DT
    torch.testing.assert_close(nxt, torch.tensor([[0.5 + v1 * DT, v1]]))
    a = math.exp(-DT / TAU)
    f1 = cart.inner_step(torch.tensor([[0.4]]), torch.tensor([[2.0]]), p)
    torch.testing.assert_close(f1, torch.tensor([[a * 0.4 + (1 - a) * 2.0]]))
    task = cart.MotorCartTask()
    x = torch.tensor([[0.8, 0.0], [0.95, 0.0], [1.01, 0.0], [-1.2, 0.0]])
    assert cart.cost(x, task).squeeze(-1).tolist() == [0.0, 0.0, 1.0, 0.0]
    assert cart.cost(x, task, margin=0.1).squeeze(-1).tolist() == [0.0, 1.0, 1.0, 0.0]
    r = cart.reward(x, task).squeeze(-1)
    assert r[0].item() == 10.0 and r[3].item() == pytest.approx(-(2.0**2) / 10)


def scalar_pi_loop(obs0, refs, k_p, k_i, command_max=10.0):
    """The closed loop written out from docs/motor_cart.md, one float at a time."""
    x, v = obs0
    f, q = 0.0, 0.0
    a = math.exp(-DT / TAU)
    out = []
    for r in refs:
        r = min(max(r, -2.0), 2.0)
        err = r - f
        q = q + DT * err
        u = k_p * err + k_i * q
        v = v + f / MASS * DT
        x = x + v * DT
        f = a * f + (1 - a) * min(max(u, -command_max), command_max)
        out.append((x, v, f, abs(err), q, u))
    return torch.tensor(out, dtype=torch.float64)


@pytest.mark.parametrize("k_p, k_i, command_max", [(1.0, 8.0, 10.0), (0.0, 2.0, 10.0),
                                                   (3.0, 16.0, 2.5)])  # the last one saturates
def test_pi_loop_matches_scalar_loop(k_p, k_i, command_max):
    g = torch.Generator().manual_seed(0)
    steps = 40
    refs = ((torch.rand(steps, generator=g) - 0.5) * 5).tolist()  # some beyond the 2 N bound
    obs0 = [-1.0, 0.3]
    env = make_motor_cart_closed_loop_env(1, k_p=k_p, k_i=k_i, command_max=command_max, seed=0)
    td = env.reset(TensorDict({"outer_state": torch.tensor([obs0])}, [1]))
    rows = []
    for r in refs:
        td = env.step(td.set("action", torch.tensor([[r]])))["next"]
        rows.append(torch.cat([td["outer_state"], td["inner_state"], td["tracking_error"],
                               td["controller_state"], td["plant_action"]], -1)[0])
    got = torch.stack(rows).double()
    want = scalar_pi_loop(obs0, refs, k_p, k_i, command_max)
    torch.testing.assert_close(got, want, rtol=2e-5, atol=2e-5)
    if command_max < 10:
        assert (want[:, 5].abs() > command_max).any()  # the clip did bind


def test_pi_controller_module():
    pi = PIController(torch.tensor([1.0, 2.0]), 4.0, dt=0.1, tracked_index=[0], feedforward=1.0)
    u, q = pi(torch.tensor([[1.0], [1.0]]), torch.tensor([[0.5], [0.0]]),
              torch.tensor([[0.2], [0.0]]))
    torch.testing.assert_close(q, torch.tensor([[0.25], [0.1]]))
    torch.testing.assert_close(u, torch.tensor([[1 + 0.5 + 4 * 0.25], [1 + 2 + 0.4]]))
    assert pi.state_size == 1
    pi.set_gains(k_i=torch.tensor([1.0, 3.0]))
    assert torch.equal(pi.gains["k_i"], torch.tensor([1.0, 3.0]))
    assert pi.column("k_i").shape == (2, 1)
    with pytest.raises(ValueError, match="k_p must be finite and >= 0"):
        PIController(-1.0, 1.0, dt=0.1, tracked_index=[0])
    with pytest.raises(ValueError, match="k_i must be finite and >= 0"):
        pi.set_gains(k_i=float("nan"))
    with pytest.raises(ValueError, match="dt must be finite and > 0"):
        PIController(1.0, 1.0, dt=0.0, tracked_index=[0])


def test_error_dynamics_are_exact():
    """xi_t = [f_t - r_t, k_i q_{t-1} - r_t] of a rollout follows xi_{t+1} = A xi_t + B dr."""
    k_p, k_i = 1.5, 6.0
    env = make_motor_cart_closed_loop_env(1, k_p=k_p, k_i=k_i, command_max=1e30, seed=0)
    g = torch.Generator().manual_seed(2)
    refs = ((torch.rand(25, generator=g) - 0.5) * 4).tolist()
    td = env.reset(TensorDict({"outer_state": torch.zeros(1, 2)}, [1]))
    xis = []
    for r in refs:
        xis.append([td["inner_state"].item() - r, k_i * td["controller_state"].item() - r])
        td = env.step(td.set("action", torch.tensor([[r]])))["next"]
    A, B = cart.error_dynamics(k_p, k_i, DT, TAU)
    xi = torch.tensor(xis, dtype=torch.float64)
    dr = torch.tensor(refs, dtype=torch.float64).diff()
    pred = xi[:-1] @ A.T + dr[:, None] * B
    torch.testing.assert_close(pred, xi[1:], rtol=1e-5, atol=1e-5)
    cert = lyapunov_certificate(A, B, margin=0.2)
    assert bool(cert.contracts) and cert.alpha < 1
    # pathwise ISS: ||xi_{t+1}||_P <= alpha ||xi_t||_P + beta |dr|
    P = cert.P
    norm = torch.einsum("ti,ij,tj->t", xi, P, xi).sqrt()
    assert bool((norm[1:] <= cert.alpha * norm[:-1] + cert.beta * dr.abs() + 1e-5).all())


def test_partial_reset_of_the_integrator():
    env = make_motor_cart_closed_loop_env(3, k_p=1.0, k_i=8.0, seed=0)

    def push(td):
        td["action"] = torch.full((3, 1), 1.5)
        return td

    last = env.rollout(10, push)[:, -1]["next"]
    before = last.clone()
    assert (before["controller_state"] != 0).all()
    out = env.reset(last.set("_reset", torch.tensor([[True], [False], [True]])))
    assert out["controller_state"][:, 0].tolist()[0] == 0.0
    assert out["controller_state"][2, 0].item() == 0.0
    for key in ("controller_state", "inner_state", "outer_state", "observation", "step_count"):
        assert torch.equal(out[key][1], before[key][1]), key
    assert out["step_count"].squeeze(-1).tolist() == [0, 10, 0]
    # a full reset zeroes every row
    assert (env.reset()["controller_state"] == 0).all()


def test_auto_reset_inside_rollout_resets_the_integrator_per_row():
    """TorchRL's partial auto-reset at the horizon clears only the finished rows' integrators."""
    env = make_motor_cart_closed_loop_env(2, k_p=1.0, k_i=8.0, max_steps=5, seed=0)
    td = env.rollout(8, lambda td: td.set("action", torch.ones(2, 1)),
                     break_when_any_done=False)
    q = td["controller_state"][0, :, 0]
    assert q[0] == 0.0 and q[5] == 0.0 and q[4] != 0.0 and q[6] != 0.0


def test_stateful_controller_in_a_custom_inner_loop():
    """InnerLoop with any controller that has ``state_size``: here two integrators."""

    class TwoIntegrators(torch.nn.Module):
        state_size = 2

        def forward(self, ref, x, s):
            s = s + torch.cat([ref - x, ref], -1)
            return s[..., :1], s

    spec = reduced_action_spec((2,))
    env = TransformedEnv(FullMotorCartEnv(batch_size=[2], seed=0),
                         InnerLoop(TwoIntegrators(), spec, reference_index=[0],
                                   control_index=[0], tracked_index=[0]))
    check_env_specs(env)
    td = env.rollout(3, lambda td: td.set("action", torch.ones(2, 1)))
    assert td["next", "controller_state"].shape == (2, 3, 2)
    torch.testing.assert_close(td["next", "controller_state"][:, :, 1],
                               torch.tensor([[1.0, 2.0, 3.0]] * 2))


def test_per_env_gains_equal_single_runs():
    kp = torch.tensor([0.0, 1.0, 2.0])
    ki = torch.tensor([2.0, 8.0, 16.0])
    obs0 = cart.sample_initial_state((3,), torch.Generator().manual_seed(0))

    def run(env, obs):
        return env.rollout(20, lambda td: td.set("action", (0.5 - td["observation"][..., :1])),
                           tensordict=TensorDict({"outer_state": obs}, env.batch_size))

    batched = run(make_motor_cart_closed_loop_env(3, kp, ki, seed=0), obs0)
    for i in range(3):
        single = run(make_motor_cart_closed_loop_env(1, float(kp[i]), float(ki[i]), seed=0),
                     obs0[i:i + 1])
        torch.testing.assert_close(batched["next", "outer_state"][i],
                                   single["next", "outer_state"][0])
    err = batched["next", "tracking_error"].mean((-2, -1))
    assert err[2] < err[1] < err[0]  # higher gains track better


def test_bad_inputs_are_named_errors():
    with pytest.raises(ValueError, match="force_max must be finite and > 0"):
        ReducedMotorCartEnv(force_max=0.0)
    with pytest.raises(ValueError, match="command_max must be finite and > 0"):
        FullMotorCartEnv(command_max=-1.0)
    with pytest.raises(ValueError, match="k_i of shape"):
        make_motor_cart_closed_loop_env(3, k_i=torch.ones(2))
    with pytest.raises(ValueError, match="params.mass of shape"):
        ReducedMotorCartEnv(batch_size=[2], params=cart.MotorCartParams(mass=torch.ones(3)))
    env = make_motor_cart_closed_loop_env(2, seed=0)
    with pytest.raises(ValueError, match="non-finite action"):
        env.step(env.reset().set("action", torch.tensor([[0.0], [float("nan")]])))
    with pytest.raises(ValueError, match="unknown plant 'boat'"):
        get_plant("boat")


def test_docs_motor_cart_code_runs():
    """The ```python blocks of docs/motor_cart.md run, in order, as one session."""
    import re
    from pathlib import Path

    doc = Path(__file__).resolve().parents[1] / "docs" / "motor_cart.md"
    text = doc.read_text()
    blocks = [(text.count("\n", 0, m.start(1)) + 1, m.group(1))
              for m in re.finditer(r"^```python\n(.*?)^```$", text, re.S | re.M)]
    assert blocks
    namespace: dict = {"__name__": "docs_motor_cart"}
    for line, source in blocks:
        exec(compile("\n" * (line - 1) + source, str(doc), "exec"), namespace)


@pytest.mark.slow
def test_closed_loop_inside_parallel_env_matches_single():
    """The integrator travels through ParallelEnv: the same trajectory as a single env."""
    from functools import partial

    from torchrl.envs import ParallelEnv

    env = ParallelEnv(2, partial(make_motor_cart_closed_loop_env, 1, k_p=0.5, k_i=4.0, seed=0),
                      mp_start_method="fork")
    g = torch.Generator().manual_seed(3)
    obs0 = cart.sample_initial_state((2, 1), g)
    refs = (torch.rand(2, 1, 12, 1, generator=g) - 0.5) * 4

    def run(e, obs, ref):
        td = e.reset(TensorDict({"outer_state": obs}, e.batch_size))
        out = []
        for t in range(ref.shape[-2]):
            td = e.step(td.set("action", ref[..., t, :]))["next"]
            out.append(torch.cat([td["outer_state"], td["inner_state"],
                                  td["controller_state"]], -1))
        return torch.stack(out, -2)

    try:
        got = run(env, obs0, refs)
    finally:
        env.close()
    single = make_motor_cart_closed_loop_env(1, k_p=0.5, k_i=4.0, seed=0)
    for i in range(2):
        torch.testing.assert_close(got[i], run(single, obs0[i], refs[i]))
    assert (got[..., 3] != 0).all()
