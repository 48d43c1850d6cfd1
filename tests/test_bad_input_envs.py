"""Bad input to the envs: every call returns finite values or raises a named ValueError.

Property-based: any action, initial state, physical parameter or gain. Then the gaps, on every
env (reduced, full, closed loop; both plants): a partial reset checks the kept rows; an action
of the wrong width, a complex, int or bool action, a step without an action, an action on a
device the env does not run on, and a ``"_reset"`` mask that is not bool or not ``[*B, 1]``
each raise a ``ValueError`` naming it; a float64 action is cast to float32.
"""

import math

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from cascade_rl.plants import motor_cart, quadrotor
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


# --------------------------------------------------------------------------- env gaps
ENVS = {
    "quadrotor reduced": lambda: quadrotor.ReducedQuadrotorEnv(batch_size=[3], seed=0),
    "quadrotor full": lambda: quadrotor.FullQuadrotorEnv(batch_size=[3], seed=0),
    "quadrotor closed loop": lambda: quadrotor.make_closed_loop_env(3, seed=0),
    "cart reduced": lambda: motor_cart.ReducedMotorCartEnv(batch_size=[3], seed=0),
    "cart full": lambda: motor_cart.FullMotorCartEnv(batch_size=[3], seed=0),
    "cart closed loop": lambda: motor_cart.make_closed_loop_env(3, seed=0),
}


@pytest.mark.parametrize("name", ENVS)
def test_a_partial_reset_checks_the_kept_rows(name):
    env = ENVS[name]()
    td = env.reset()
    td["outer_state"][1, 0] = float("nan")
    td["_reset"] = torch.tensor([[True], [False], [False]])
    with pytest.raises(ValueError, match=r"non-finite initial state 'outer_state' at env "
                                         r"indices \[\[1\]\]"):
        env.reset(td)


@pytest.mark.parametrize("name", ENVS)
def test_an_action_of_the_wrong_width_is_refused(name):
    env = ENVS[name]()
    n = env.action_spec.shape[-1]
    for width in (n + 1, n - 1):
        if width < 1:
            continue
        td = env.reset().set("action", torch.zeros(3, width))
        with pytest.raises(ValueError, match="action must have"):
            env.step(td)


@pytest.mark.parametrize("name", ENVS)
def test_a_float64_action_is_cast_to_float32(name):
    env, twin = ENVS[name](), ENVS[name]()  # same seed: the same initial states
    n = env.action_spec.shape[-1]
    td = env.reset().set("action", torch.full((3, n), 0.1, dtype=torch.float64))
    out = env.step(td)["next"]
    for key, value in out.items(True, True):  # states, filter state, reward, cost...
        if value.is_floating_point():
            assert value.dtype == torch.float32, key
    assert env.observation_spec["observation"].is_in(out["observation"])
    td = twin.reset().set("action", torch.full((3, n), 0.1, dtype=torch.float32))
    assert torch.equal(twin.step(td)["next", "observation"], out["observation"])  # same step


def test_huge_gains_are_refused_at_construction():
    with pytest.raises(ValueError, match="omega_n=1e\\+20.*non-finite gain"):
        quadrotor.make_closed_loop_env(2, omega_n=1e20, seed=0)


@pytest.mark.parametrize("make, arg, value, kind", [
    (lambda v: quadrotor.make_closed_loop_env(2, omega_n=v), "omega_n", "6", "str"),
    (lambda v: quadrotor.make_closed_loop_env(2, zeta=v), "zeta", [0.5, "x"], "list"),
    (lambda v: motor_cart.make_closed_loop_env(2, k_p=v), "k_p", "1", "str"),
    (lambda v: quadrotor.ReducedQuadrotorEnv(batch_size=v), "batch_size", -3, "(-3,)"),
    (lambda v: quadrotor.ReducedQuadrotorEnv(batch_size=v), "batch_size", "3", "str"),
    (lambda v: motor_cart.FullMotorCartEnv(batch_size=v), "batch_size", 2.5, "float"),
])
def test_wrong_argument_types_are_named(make, arg, value, kind):
    with pytest.raises(ValueError) as info:
        make(value)
    assert arg in str(info.value) and kind in str(info.value), str(info.value)


def test_given_initial_states_are_checked():
    env = quadrotor.ReducedQuadrotorEnv(batch_size=[2], seed=0)
    with pytest.raises(ValueError, match="non-finite initial state"):
        env.reset(TensorDict({"outer_state": torch.full((2, 4), float("inf"))}, [2]))
    with pytest.raises(ValueError, match="must have shape"):
        env.reset(TensorDict({"outer_state": torch.zeros(2, 3)}, [2]))


@pytest.mark.parametrize("name", ENVS)
@pytest.mark.parametrize("dtype", [torch.complex64, torch.int64, torch.int32, torch.bool])
def test_an_action_that_is_not_real_floating_point_is_named(name, dtype):
    env = ENVS[name]()
    td = env.reset().set("action", torch.zeros(3, env.action_spec.shape[-1], dtype=dtype))
    with pytest.raises(ValueError, match=f"action must be a real floating-point tensor, got "
                                         f"{dtype}"):
        env.step(td)


@pytest.mark.parametrize("name", ENVS)
def test_a_step_without_an_action_is_named(name):
    env = ENVS[name]()
    with pytest.raises(ValueError, match='the step needs an "action" tensor'):
        env.step(env.reset())


@pytest.mark.parametrize("name", ENVS)
def test_an_action_on_another_device_is_named(name):
    env = ENVS[name]()
    td = env.reset()
    td = TensorDict(dict(td.items()), batch_size=td.batch_size)  # no device: kept as given
    td.set("action", torch.zeros(3, env.action_spec.shape[-1], device="meta"))
    with pytest.raises(ValueError, match="action is on device meta, the env runs on cpu"):
        env.step(td)


@pytest.mark.parametrize("name", ENVS)
@pytest.mark.parametrize("mask, message", [
    (torch.ones(3, 1, dtype=torch.int64), 'mask must be a bool tensor .* got torch.int64'),
    (torch.ones(3, 1), 'mask must be a bool tensor .* got torch.float32'),
    (torch.ones(3, 2, dtype=torch.bool), r"mask must have shape \(3, 1\) .* got \(3, 2\)"),
    (torch.ones(3, 1, 1, dtype=torch.bool),
     r"mask must have shape \(3, 1\) .* got \(3, 1, 1\)"),
])
def test_a_bad_reset_mask_is_named(name, mask, message):
    env = ENVS[name]()
    td = env.reset().set("_reset", mask)
    with pytest.raises(ValueError, match=message):
        env.reset(td)


@pytest.mark.parametrize("name", ENVS)
def test_a_bool_mask_of_batch_shape_resets_the_masked_rows(name):
    env = ENVS[name]()
    td = env.reset()
    kept = td["observation"].clone()
    td["_reset"] = torch.tensor([False, True, False])
    out = env.reset(td)
    assert torch.equal(out["observation"][0], kept[0])
    assert torch.equal(out["observation"][2], kept[2])
