import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from cascade_rl.plants.quadrotor import (
    FullQuadrotorEnv,
    ReducedQuadrotorEnv,
    make_closed_loop_env,
    reduced_action_spec,
)
from cascade_rl.transforms import InnerLoop, PDController, PDInnerLoop, ReferenceRateFilter

DT, TF, J, G = 0.05, 0.1, 0.02, 9.81


def quad_pd_loop(omega_n, zeta, spec):
    """The quadrotor's PD pitch loop (the layout make_closed_loop_env supplies)."""
    return PDInnerLoop(omega_n, zeta, spec, inertia=J, feedthrough_offset=G, reference_index=[1],
                       control_index=[1], tracked_index=[0], rate_index=[1])


def quad_filter(**kw):
    return ReferenceRateFilter([1], dt=DT, time_constant=TF, **kw)


def scalar_closed_loop(obs0, refs, dFs, wn, zeta, reset_mode="hold"):
    """The closed loop written out from the equations of SPEC §1 and §3, one float at a time."""
    px, vx, pz, vz = obs0
    th, thd = 0.0, 0.0
    a_f = math.exp(-DT / TF)
    kp, kd = J * wn**2, 2 * J * zeta * wn
    prev, est = (refs[0] if reset_mode == "hold" else 0.0), 0.0
    out = []
    for r, dF in zip(refs, dFs):
        r = min(max(r, -0.5), 0.5)
        raw = (r - prev) / DT
        est = a_f * est + (1 - a_f) * raw
        prev = r
        err = abs(th - r)
        m = -kp * (th - r) - kd * (thd - est)
        f = G + dF
        vx = vx + f * math.sin(th) * DT
        vz = vz + (f * math.cos(th) - G) * DT
        px, pz = px + vx * DT, pz + vz * DT
        thd = thd + m / J * DT
        th = th + thd * DT
        out.append((px, vx, pz, vz, th, thd, err, est, m))
    return torch.tensor(out, dtype=torch.float64)


def run_closed_loop(env, obs0, actions):
    td = env.reset(TensorDict({"outer_state": obs0}, env.batch_size))
    rows = []
    for t in range(actions.shape[-2]):
        td["action"] = actions[..., t, :]
        td = env.step(td)
        nxt = td["next"]
        rows.append(torch.cat([nxt["outer_state"], nxt["inner_state"], nxt["tracking_error"],
                               nxt["reference_rate"], nxt["plant_action"][..., 1:]], -1))
        td = td["next"]
    return torch.stack(rows, -2)


@pytest.mark.parametrize("reset_mode", ["hold", "zero"])
def test_filter_and_pd_match_scalar_loop(reset_mode):
    g = torch.Generator().manual_seed(0)
    steps = 40
    actions = torch.stack([(torch.rand(steps, generator=g) - 0.5) * 4,
                           (torch.rand(steps, generator=g) - 0.5) * 1.4], -1)
    obs0 = torch.tensor([2.0, 0.3, 4.0, -0.5])
    env = make_closed_loop_env(1, omega_n=4.0, zeta=0.3, reset_mode=reset_mode)
    got = run_closed_loop(env, obs0[None], actions[None])[0].double()
    want = scalar_closed_loop(obs0.tolist(), actions[:, 1].tolist(), actions[:, 0].tolist(),
                              4.0, 0.3, reset_mode)
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-4)


def test_per_env_gains_equal_separate_runs():
    wn = torch.tensor([2.0, 5.0, 9.0, 12.0])
    zeta = torch.tensor([0.2, 0.6, 0.4, 1.0])
    g = torch.Generator().manual_seed(1)
    actions = (torch.rand(4, 30, 2, generator=g) - 0.5) * torch.tensor([8.0, 1.0])
    obs0 = torch.rand(4, 4, generator=g) * 5
    batched = run_closed_loop(make_closed_loop_env(4, wn, zeta), obs0, actions)
    for i in range(4):
        single = run_closed_loop(make_closed_loop_env(1, float(wn[i]), float(zeta[i])),
                                 obs0[i:i + 1], actions[i:i + 1])
        torch.testing.assert_close(batched[i:i + 1], single)


def test_gains_changeable_after_construction():
    env = make_closed_loop_env(3, omega_n=6.0, zeta=0.7)
    loop = env.inner_loop
    loop.set_gains(omega_n=torch.tensor([2.0, 3.0, 4.0]), zeta=torch.tensor([0.2, 0.2, 0.2]))
    assert torch.equal(loop.gains["omega_n"], torch.tensor([2.0, 3.0, 4.0]))
    assert torch.equal(env.gains["zeta"], torch.tensor([0.2, 0.2, 0.2]))
    # at theta = theta_dot = 0 and a zero reference rate the PD law is u = K_p r, K_p = J w_n^2
    ref = torch.full((3, 1), 0.1)
    u = loop.controller(ref, torch.zeros(3, 2), torch.zeros(3, 1))
    torch.testing.assert_close(u[:, 0], 0.1 * J * torch.tensor([4.0, 9.0, 16.0]))
    with pytest.raises(ValueError, match="omega_n"):
        loop.set_gains(omega_n=torch.tensor([1.0, -1.0, 2.0]))
    with pytest.raises(ValueError, match="zeta"):
        loop.set_gains(zeta=float("nan"))
    with pytest.raises(ValueError, match="unknown gain"):
        loop.set_gains(k_p=1.0)
    assert torch.equal(loop.gains["omega_n"], torch.tensor([2.0, 3.0, 4.0]))  # all or nothing


def test_policy_sees_reduced_action_spec():
    reduced = ReducedQuadrotorEnv(batch_size=[3])
    closed = make_closed_loop_env(3)
    assert closed.action_spec == reduced.action_spec
    assert FullQuadrotorEnv(batch_size=[3]).action_spec != reduced.action_spec


def test_inverse_path_writes_plant_action():
    env = make_closed_loop_env(2, omega_n=5.0, zeta=0.5)
    td = env.reset()
    td["action"] = torch.tensor([[1.0, 0.2], [-2.0, -0.1]])
    inv = env.transform.inv(td.clone())
    # F = hover + dF, M = K_p theta* at theta = theta_dot = 0 (est_0 = 0 on the first step)
    torch.testing.assert_close(inv["action"][:, 0], torch.tensor([G + 1.0, G - 2.0]))
    torch.testing.assert_close(inv["action"][:, 1], J * 25 * torch.tensor([0.2, -0.1]))
    # the caller's policy action is left alone
    assert torch.equal(td["action"], torch.tensor([[1.0, 0.2], [-2.0, -0.1]]))


def test_transform_clone_and_over_batched_env():
    loop = make_closed_loop_env(2).transform
    cloned = loop.clone()
    base = FullQuadrotorEnv(batch_size=[2, 3])
    spec = reduced_action_spec(base.batch_size)
    env = TransformedEnv(base, Compose(quad_pd_loop(6.0, 0.7, spec), quad_filter()))
    check_env_specs(env)
    env2 = TransformedEnv(FullQuadrotorEnv(batch_size=[2]), cloned)
    check_env_specs(env2)


def test_transform_outside_serial_env():
    base = SerialEnv(2, lambda: FullQuadrotorEnv(batch_size=[3], seed=0))
    spec = reduced_action_spec(base.batch_size)
    env = TransformedEnv(base, Compose(quad_pd_loop(torch.full((2, 3), 4.0), 0.5, spec),
                                       quad_filter()))
    check_env_specs(env)
    td = env.rollout(5)
    assert td["next", "tracking_error"].shape == (2, 3, 5, 1)
    env.close()


@pytest.mark.slow
def test_closed_loop_inside_parallel_env_matches_single():
    env = ParallelEnv(2, lambda: make_closed_loop_env(1, omega_n=3.0, zeta=0.3, seed=0),
                      mp_start_method="fork")
    try:
        g = torch.Generator().manual_seed(2)
        obs0 = torch.rand(2, 1, 4, generator=g) * 5
        actions = (torch.rand(2, 1, 12, 2, generator=g) - 0.5)
        got = run_closed_loop(env, obs0, actions)
    finally:
        env.close()
    single = make_closed_loop_env(1, omega_n=3.0, zeta=0.3)
    for i in range(2):
        torch.testing.assert_close(got[i], run_closed_loop(single, obs0[i], actions[i]))


def test_partial_reset_resets_filter_state_only_for_masked_rows():
    env = make_closed_loop_env(2, omega_n=3.0, zeta=0.3)
    td = env.rollout(4, break_when_any_done=False)[..., -1]["next"]
    rate = td["reference_rate"].clone()
    td["_reset"] = torch.tensor([[True], [False]])
    out = env.reset(td)
    assert out["reference_rate"][0].item() == 0.0 and out["reference_init"][0].item()
    assert torch.equal(out["reference_rate"][1], rate[1]) and not out["reference_init"][1].item()


def test_filter_must_sit_outside_inner_loop():
    base = FullQuadrotorEnv(batch_size=[1])
    spec = reduced_action_spec(base.batch_size)
    env = TransformedEnv(base, Compose(quad_filter(), quad_pd_loop(6.0, 0.7, spec)))
    td = env.reset()
    td["action"] = torch.zeros(1, 2)
    with pytest.raises(KeyError, match="after the inner loop"):
        # PD runs first on the inverse path and finds no estimated rate for this step
        env.step(td)


def test_filter_clips_reference_on_a_fresh_env():
    env = make_closed_loop_env(1, seed=0)
    td = env.reset()  # no spec computed before the first step
    out = env.step(td.set("action", torch.tensor([[0.0, 3.0]])))
    assert out["next", "reference_prev"].item() == 0.5


def test_gain_shape_must_broadcast_to_batch():
    with pytest.raises(ValueError, match="omega_n of shape"):
        make_closed_loop_env(2, omega_n=torch.ones(3))


def test_generic_inner_loop_custom_controller():
    """A P controller on a made-up plant layout: the transform knows nothing of quadrotors."""

    class P(torch.nn.Module):
        def forward(self, ref, x):
            return 2.0 * (ref - x[..., :1])

    spec = reduced_action_spec((1,))
    loop = InnerLoop(P(), spec, reference_index=[1], control_index=[1], tracked_index=[0],
                     feedthrough_offset=G)
    env = TransformedEnv(FullQuadrotorEnv(batch_size=[1]), loop)
    check_env_specs(env)
    td = env.reset()
    td["action"] = torch.tensor([[0.0, 0.3]])
    out = env.step(td)
    torch.testing.assert_close(out["next", "plant_action"], torch.tensor([[G, 0.6]]))


def test_bad_transform_arguments():
    spec = reduced_action_spec((1,))
    pd = PDController(1.0, 1.0, inertia=J, position_index=[0], rate_index=[1])
    with pytest.raises(ValueError, match="reset_mode"):
        quad_filter(reset_mode="previous")
    with pytest.raises(ValueError, match="time_constant"):
        ReferenceRateFilter([1], dt=DT, time_constant=-1.0)
    with pytest.raises(ValueError, match="dt"):
        ReferenceRateFilter([1], dt=0.0, time_constant=TF)
    with pytest.raises(ValueError, match="index"):
        ReferenceRateFilter([], dt=DT, time_constant=TF)
    with pytest.raises(ValueError, match="reference_index"):
        InnerLoop(pd, spec, reference_index=[5], control_index=[1], tracked_index=[0])
    with pytest.raises(ValueError, match="inertia"):
        PDController(1.0, 1.0, inertia=0.0, position_index=[0], rate_index=[1])
    with pytest.raises(ValueError, match="omega_n"):
        PDController(0.0, 1.0, inertia=J, position_index=[0], rate_index=[1])
