"""Property-based bad-input tests: every call returns finite values or raises a named ValueError."""

import math

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from cascade_rl.plants.quadrotor import (
    FullQuadrotorEnv,
    QuadrotorParams,
    ReducedQuadrotorEnv,
    make_closed_loop_env,
)

SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
BAD_FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e30, -1e30, 3e38, 0.0]),
)


def finite_td(td):
    return all(torch.isfinite(v).all() for v in td.values(True, True) if v.is_floating_point())


@SETTINGS
@given(action=st.lists(BAD_FLOATS, min_size=2, max_size=2),
       kind=st.sampled_from(["reduced", "full", "closed_loop"]))
def test_any_action(action, kind):
    env = {"reduced": lambda: ReducedQuadrotorEnv(batch_size=[1], seed=0),
           "full": lambda: FullQuadrotorEnv(batch_size=[1], seed=0),
           "closed_loop": lambda: make_closed_loop_env(1, seed=0)}[kind]()
    td = env.reset().set("action", torch.tensor([action]))
    try:
        out = env.step(td)
    except ValueError as err:
        assert "non-finite action" in str(err)
        assert not all(math.isfinite(a) for a in action)
        return
    assert finite_td(out["next"])


@SETTINGS
@given(state=st.lists(BAD_FLOATS, min_size=4, max_size=4),
       inner=st.lists(BAD_FLOATS, min_size=2, max_size=2))
def test_any_initial_state(state, inner):
    env = make_closed_loop_env(1, seed=0)
    given_td = TensorDict({"outer_state": torch.tensor([state]),
                           "inner_state": torch.tensor([inner])}, [1])
    try:
        td = env.reset(given_td)
        out = env.step(td.set("action", torch.tensor([[1.0, 0.1]])))
    except ValueError as err:
        msg = str(err)
        assert "non-finite" in msg and ("initial state" in msg or "after step" in msg
                                        or "action" in msg), msg
        return
    assert finite_td(out["next"])


@SETTINGS
@given(name=st.sampled_from(["mass", "gravity", "inertia", "dt", "noise_std"]),
       value=BAD_FLOATS)
def test_any_physical_parameter(name, value):
    try:
        params = QuadrotorParams(**{name: value})
    except ValueError as err:
        assert name in str(err)
        return
    env = ReducedQuadrotorEnv(batch_size=[2], params=params, seed=0)
    td = env.reset().set("action", torch.zeros(2, 2))
    try:
        out = env.step(td)
    except ValueError as err:
        assert "non-finite" in str(err)
        return
    assert finite_td(out["next"])


@SETTINGS
@given(omega_n=BAD_FLOATS, zeta=BAD_FLOATS)
def test_any_gain(omega_n, zeta):
    try:
        env = make_closed_loop_env(1, omega_n=omega_n, zeta=zeta, seed=0)
    except ValueError as err:
        assert "omega_n" in str(err) or "zeta" in str(err)
        return
    td = env.reset()
    try:
        for _ in range(3):
            td = env.step(td.set("action", torch.tensor([[0.0, 0.3]])))["next"]
    except ValueError as err:
        assert "non-finite" in str(err)
        return
    assert finite_td(td)


@pytest.mark.parametrize("make", [lambda: ReducedQuadrotorEnv(batch_size=[0]),
                                  lambda: FullQuadrotorEnv(batch_size=[2, 0]),
                                  lambda: make_closed_loop_env(0)])
def test_empty_batch_is_a_named_error(make):
    with pytest.raises(ValueError, match="batch_size must be non-empty"):
        make()
