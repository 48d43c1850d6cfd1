"""Tests for cascade_rl.objectives.lagrangian.LagrangeMultiplier."""

import math

import pytest
import torch

from cascade_rl.objectives.lagrangian import LagrangeMultiplier

f32 = torch.float32


def _expected_da(lam, cost, delta, lr):
    """The paper's projected dual-ascent step, computed in float32."""
    lam, cost, delta, lr = (torch.tensor(v, dtype=f32) for v in (lam, cost, delta, lr))
    return torch.clamp(lam + lr * (cost - delta), min=0.0)


@pytest.mark.parametrize("cost", [0.3, 0.0])  # positive and negative violation
def test_dual_ascent_matches_formula(cost):
    lag = LagrangeMultiplier(delta=0.025, lambda_0=0.7, lr=0.1)
    new = lag.update(cost)
    assert new.shape == (1,) and new.dtype == f32
    assert torch.equal(new, _expected_da(0.7, cost, 0.025, 0.1).reshape(1))
    assert torch.equal(lag.lambda_, new) and torch.equal(lag(), new)
    assert int(lag.num_updates) == 1


def test_dual_ascent_projection_at_zero():
    lag = LagrangeMultiplier(delta=0.025, lambda_0=0.01, lr=1.0)
    assert lag.update(0.0).item() == 0.0
    assert lag.item() == 0.0
    # stays at 0 while satisfied, then rises again on a violation
    assert lag.update(0.0).item() == 0.0
    assert lag.update(0.525).item() == pytest.approx(0.5)


def test_asymmetric_lr_up():
    lag = LagrangeMultiplier(delta=0.25, lambda_0=1.0, lr=0.5, lr_up=2.0)
    assert lag.update(0.75).item() == 2.0  # 1 + 2.0 * 0.5
    assert lag.update(0.0).item() == 1.875  # 2 - 0.5 * 0.25
    sym = LagrangeMultiplier(delta=0.25, lambda_0=1.0, lr=0.5)
    assert sym.update(0.75).item() == 1.25


def test_lambda_max_clamp():
    lag = LagrangeMultiplier(delta=0.25, lambda_0=1.0, lr=1.0, lambda_max=2.0)
    for _ in range(5):
        lag.update(1.25)
    assert lag.item() == 2.0
    assert lag.update(0.0).item() == 1.75  # clamping leaves no excess to unwind


def test_pid_integral_and_lambda_nonnegative():
    torch.manual_seed(0)
    pid = LagrangeMultiplier(delta=0.5, lambda_0=0.2, mode="pid", kp=2.0, ki=0.1, kd=1.0)
    for _ in range(30):
        pid.update(torch.rand(()) * 0.2)  # always satisfied: err < 0
        assert (pid.integral >= 0).all() and (pid.lambda_ >= 0).all()
    assert pid.integral.item() == 0.0 and pid.item() == 0.0
    # no negative windup: a violation pushes lambda up immediately
    assert pid.update(1.0).item() > 0.5


def test_pid_reduces_to_dual_ascent():
    torch.manual_seed(0)
    costs = torch.rand(50, 3) * 0.1
    kw = dict(delta=[0.025, 0.05, 0.01], lambda_0=[1.0, 0.0, 0.3], lambda_max=[math.inf, 2.0, 5.0])
    da = LagrangeMultiplier(mode="dual_ascent", lr=[0.5, 1.0, 3.0], **kw)
    pid = LagrangeMultiplier(mode="pid", ki=[0.5, 1.0, 3.0], kp=0.0, kd=0.0, **kw)
    for c in costs:
        assert torch.equal(da.update(c), pid.update(c))


def test_pid_proportional_reacts_within_one_step():
    i_only = LagrangeMultiplier(delta=0.1, lambda_0=0.0, mode="pid", ki=0.01)
    with_p = LagrangeMultiplier(delta=0.1, lambda_0=0.0, mode="pid", ki=0.01, kp=5.0)
    for _ in range(5):
        i_only.update(0.05)
        with_p.update(0.05)
    assert with_p.item() == 0.0
    i_only.update(0.3)
    with_p.update(0.3)
    assert with_p.item() == pytest.approx(5.0 * 0.2 + 0.01 * 0.2, rel=1e-5)
    assert with_p.item() > 100 * i_only.item()


def test_pid_derivative_only_for_increases():
    pid = LagrangeMultiplier(delta=10.0, lambda_0=0.0, mode="pid", ki=0.0, kd=2.0)
    assert pid.update(1.0).item() == 0.0  # no history: derivative is 0
    assert pid.update(3.0).item() == pytest.approx(4.0)  # 2 * (3 - 1)
    assert pid.update(2.0).item() == 0.0  # decrease: no (negative) derivative term
    assert pid.update(2.0).item() == 0.0


def test_pid_derivative_delay_and_ema():
    pid = LagrangeMultiplier(delta=10.0, lambda_0=0.0, mode="pid", ki=0.0, kd=1.0, d_delay=2)
    pid.update(1.0)
    pid.update(2.0)
    assert pid.update(4.0).item() == pytest.approx(3.0)  # 4 - C_{t-2}
    ema = LagrangeMultiplier(delta=10.0, lambda_0=0.0, mode="pid", ki=0.0, kd=1.0, ema_alpha_d=0.5)
    ema.update(0.0)
    assert ema.update(4.0).item() == pytest.approx(2.0)  # smoothed cost 0 -> 2


def test_vector_constraints_independent():
    kw = dict(delta=[0.1, 0.2], lambda_0=[1.0, 0.5], lr=[0.5, 0.25])
    a, b = LagrangeMultiplier(**kw), LagrangeMultiplier(**kw)
    assert a.lambda_.shape == (2,)
    la = a.update(torch.tensor([0.3, 0.4]))
    lb = b.update(torch.tensor([0.0, 0.4]))  # only constraint 0's cost differs
    assert la[1] == lb[1] and la[0] != lb[0]
    assert torch.equal(la, _expected_da([1.0, 0.5], [0.3, 0.4], [0.1, 0.2], [0.5, 0.25]))
    # scalar cost broadcasts to every constraint
    assert a.update(0.2).shape == (2,)
    pid_kw = dict(delta=[0.1, 0.2], mode="pid", kp=1.0, kd=1.0, ema_alpha_p=0.3)
    p, q = LagrangeMultiplier(**pid_kw), LagrangeMultiplier(**pid_kw)
    for c0 in (0.5, 0.0, 0.9):
        lp, lq = p.update(torch.tensor([c0, 0.3])), q.update(torch.tensor([0.05, 0.3]))
        assert lp[1] == lq[1] and lp[0] != lq[0]


def test_penalty_shapes():
    lag = LagrangeMultiplier(delta=[0.1, 0.2], lambda_0=[2.0, 3.0])
    cost = torch.ones(4, 5, 2, dtype=torch.float64)
    out = lag.penalty(cost)
    assert out.shape == (4, 5) and out.dtype == torch.float64
    assert torch.all(out == 5.0)
    with pytest.raises(ValueError, match="cost"):
        lag.penalty(torch.ones(3))
    with pytest.raises(ValueError, match="n=2"):
        lag.item()


@pytest.mark.parametrize(
    "kw",
    [
        dict(mode="dual_ascent", lr=0.3, lr_up=0.7, lambda_max=4.0),
        dict(mode="pid", kp=0.5, ki=0.2, kd=0.3, ema_alpha_p=0.4, ema_alpha_d=0.6, d_delay=3),
    ],
)
def test_state_dict_round_trip_bit_exact(kw):
    torch.manual_seed(0)
    costs = torch.rand(40, 2)
    a = LagrangeMultiplier(delta=[0.3, 0.6], lambda_0=0.5, **kw)
    for c in costs[:15]:
        a.update(c)
    sd = {k: v.clone() for k, v in a.state_dict().items()}
    assert {"multiplier", "integral", "p_ema", "c_ema", "c_hist", "num_updates"} <= set(sd)
    b = LagrangeMultiplier(delta=[0.3, 0.6], lambda_0=2.0, **kw)  # different initial state
    b.load_state_dict(sd)
    assert int(b.num_updates) == 15 and torch.equal(a.lambda_, b.lambda_)
    for c in costs[15:]:
        assert torch.equal(a.update(c), b.update(c))
    assert torch.equal(a.integral, b.integral) and torch.equal(a.c_hist, b.c_hist)


def test_buffers_move_with_module():
    lag = LagrangeMultiplier(delta=[0.1, 0.2]).to("cpu")
    assert {n for n, _ in lag.named_buffers()} >= {"multiplier", "delta", "num_updates"}
    assert not any(p.requires_grad for p in lag.buffers()) and len(list(lag.parameters())) == 0
    dev = "cuda" if torch.cuda.is_available() else "meta"
    moved = LagrangeMultiplier(delta=[0.1, 0.2], mode="pid").to(dev)
    assert all(b.device.type == dev for b in moved.buffers())
    if dev == "cuda":
        assert moved.update(torch.tensor([0.5, 0.0])).device.type == "cuda"


def test_extra_repr():
    r = repr(LagrangeMultiplier(delta=0.05, lambda_0=1.5, mode="pid"))
    assert "mode='pid'" in r and "delta=[0.05]" in r and "lambda=[1.5]" in r


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        (dict(delta=0.0), "delta"),
        (dict(delta=-0.1), "delta"),
        (dict(delta=float("nan")), "delta"),
        (dict(delta=float("inf")), "delta"),
        (dict(delta=[]), "delta"),
        (dict(delta=[[0.1, 0.2]]), "delta"),
        (dict(delta="abc"), "delta"),
        (dict(lambda_0=-1.0), "lambda_0"),
        (dict(lambda_0=float("nan")), "lambda_0"),
        (dict(mode="adam"), "mode"),
        (dict(lr=-0.1), "lr"),
        (dict(lr=0.0), "lr"),
        (dict(lr=float("nan")), "lr"),
        (dict(lr_up=-1.0), "lr_up"),
        (dict(lambda_max=0.5, lambda_0=1.0), "lambda_max"),
        (dict(lambda_max=float("nan")), "lambda_max"),
        (dict(kp=-1.0), "kp"),
        (dict(ki=float("nan")), "ki"),
        (dict(kd=-0.5), "kd"),
        (dict(ema_alpha_p=1.0), "ema_alpha_p"),
        (dict(ema_alpha_p=-0.1), "ema_alpha_p"),
        (dict(ema_alpha_d=1.5), "ema_alpha_d"),
        (dict(d_delay=0), "d_delay"),
        (dict(d_delay=1.5), "d_delay"),
        (dict(delta=[0.1, 0.2], lr=[0.1, 0.2, 0.3]), "lr"),
        (dict(delta=[0.1, 0.2], ki=[0.1, 0.2, 0.3]), "ki"),
        (dict(delta=0.1, lambda_0=[1.0, 2.0]), "lambda_0"),
    ],
)
def test_invalid_arguments_raise(kw, name):
    with pytest.raises(ValueError, match=f"`{name}`") as info:
        LagrangeMultiplier(**kw)
    assert "must" in str(info.value) and "got" in str(info.value)


@pytest.mark.parametrize("mode", ["dual_ascent", "pid"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), [0.1, float("nan")]])
def test_non_finite_cost_raises_and_keeps_state(mode, bad):
    lag = LagrangeMultiplier(delta=[0.1, 0.2], lambda_0=0.5, mode=mode, kp=1.0)
    lag.update(torch.tensor([0.3, 0.0]))
    before = {k: v.clone() for k, v in lag.state_dict().items()}
    with pytest.raises(ValueError, match=r"cost_estimate.*(nan|inf)"):
        lag.update(torch.tensor(bad) if isinstance(bad, list) else bad)
    after = lag.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    with pytest.raises(ValueError, match="shape"):
        lag.update(torch.zeros(3))
