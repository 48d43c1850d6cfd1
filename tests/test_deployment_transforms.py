"""The deployed plant's transforms (ActuatorLag, MeasurementDelay, MeasurementNoise) and the
closed loop of a Deployment (``docs/new_plant.md``, "Deployment"): single env, SerialEnv, a batched
env, partial reset, clone, and degenerate deployments equal to the plant built with those values.
"""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from cascade_rl.envs import ClosedLoopEnv, FullEnv, tensor_step
from cascade_rl.plants import Deployment, get_plant
from cascade_rl.plants.quadrotor import FullQuadrotorEnv, QuadrotorParams
from cascade_rl.transforms import (
    ActuatorLag,
    InnerLoop,
    MeasurementDelay,
    MeasurementNoise,
    PDController,
    ReferenceRateFilter,
)

QUAD = get_plant("quadrotor")
CART = get_plant("motor_cart")
ENV, LOOP = QUAD.env_config(), QUAD.inner_loop_config()
HOVER = float(torch.tensor(9.81))


def _gains(plant, shape, il=None):
    il = il or plant.inner_loop_config()
    return {k: torch.full(shape, v) for k, v in plant.gain_values(il).items()}


def _actions(plant, env, n, steps, seed=0):
    g = torch.Generator().manual_seed(seed)
    low, high = (torch.tensor(b) for b in plant.action_bounds(env))
    return [low + (high - low) * torch.rand((*n, low.numel()), generator=g) for _ in range(steps)]


def _run(env, actions, td=None):
    td = env.reset() if td is None else td
    out = []
    for a in actions:
        td = env.step(td.set("action", a))
        out.append(td["next"].clone())
        td = td["next"]
    return out


def _equal_runs(a, b, keys=("outer_state", "inner_state", "reward", "cost")):
    for x, y in zip(a, b):
        for k in keys:
            assert torch.equal(x[k], y[k]), k


def _full(batch=2, **kw):
    return FullQuadrotorEnv(batch_size=[batch], seed=0, **kw)


MAKERS = {
    "lag": lambda: ActuatorLag(1, time_constant=torch.tensor([0.0, 0.05]), dt=0.05),
    "delay": lambda: MeasurementDelay(torch.tensor([0, 3]), size=2),
    "noise": lambda: MeasurementNoise(torch.tensor([[0.0], [0.01]]), size=2, seed=0),
}


@pytest.mark.parametrize("kind", list(MAKERS))
def test_single_env_specs_and_keys(kind):
    env = TransformedEnv(_full(), MAKERS[kind]())
    check_env_specs(env)
    td = env.rollout(4)
    key = "actuator_state" if kind == "lag" else "measured_inner_state"
    assert td["next", key].shape[:2] == (2, 4)


@pytest.mark.parametrize("kind", list(MAKERS))
def test_serial_env(kind):
    env = SerialEnv(2, lambda: TransformedEnv(_full(), MAKERS[kind]()))
    check_env_specs(env)
    assert env.rollout(3)["next", "outer_state"].shape == (2, 2, 3, 4)


@pytest.mark.parametrize("kind", list(MAKERS))
def test_clone_is_independent(kind):
    t = MAKERS[kind]()
    c = t.clone()
    assert c.parent is None
    for name, buf in c.named_buffers():
        assert buf.data_ptr() != dict(t.named_buffers())[name].data_ptr()
    env = TransformedEnv(_full(), c)
    check_env_specs(env)


def test_actuator_lag_is_the_exact_first_order_lag_and_zero_is_the_identity():
    tau = torch.tensor([0.0, 0.05])
    env = TransformedEnv(_full(), ActuatorLag(1, time_constant=tau, dt=0.05))
    plain = _full()
    a = torch.tensor([[HOVER, 0.2], [HOVER, 0.2]])
    td, ptd = env.reset(), plain.reset()
    y = torch.zeros(2)
    pole = math.exp(-1.0)
    for _ in range(4):
        td = env.step(td.set("action", a.clone()))
        ptd = plain.step(ptd.set("action", a.clone()))
        y = torch.stack([torch.tensor(0.2), pole * y[1] + (1 - pole) * 0.2])
        torch.testing.assert_close(td["next", "actuator_state"][:, 0], y)
        # tau = 0: the plain plant bit for bit
        assert torch.equal(td["next", "inner_state"][0], ptd["next", "inner_state"][0])
        td, ptd = td["next"], ptd["next"]


def test_measurement_delay_reads_the_state_of_d_steps_ago():
    env = TransformedEnv(_full(3), MeasurementDelay(torch.tensor([0, 1, 2]), size=2))
    td = env.reset()
    assert torch.equal(td["measured_inner_state"], td["inner_state"])
    history = [td["inner_state"]]
    for _ in range(4):
        td = env.step(td.set("action", torch.tensor([[HOVER, 0.3]] * 3)))["next"]
        history.append(td["inner_state"])
        for b, d in enumerate((0, 1, 2)):
            want = history[max(len(history) - 1 - d, 0)][b]
            assert torch.equal(td["measured_inner_state"][b], want)
    assert torch.equal(td["inner_state"], history[-1])  # the physical state untouched


@pytest.mark.parametrize("kind", list(MAKERS))
def test_partial_reset_keeps_the_other_rows(kind):
    env = TransformedEnv(_full(), MAKERS[kind]())
    td = env.reset()
    for _ in range(3):
        td = env.step(td.set("action", torch.tensor([[HOVER, 0.3]] * 2)))["next"]
    key = "actuator_state" if kind == "lag" else "measured_inner_state"
    before = td[key].clone()
    td["_reset"] = torch.tensor([[True], [False]])
    out = env.reset(td)
    assert torch.equal(out[key][1], before[1])
    if kind == "lag":
        assert torch.equal(out[key][0], torch.zeros(1))
    else:
        assert not torch.equal(out[key][0], before[0]) or kind == "noise"


def test_transforms_over_a_batched_env():
    env = TransformedEnv(FullQuadrotorEnv(batch_size=[2, 3], seed=0), Compose(
        ActuatorLag(1, time_constant=torch.full((2, 3), 0.02), dt=0.05),
        MeasurementDelay(torch.tensor([[0, 1, 2], [2, 1, 0]]), size=2),
        MeasurementNoise(0.01, size=2, in_key="measured_inner_state")))
    check_env_specs(env)
    assert env.rollout(3)["next", "measured_inner_state"].shape == (2, 3, 3, 2)


def test_measurement_noise_leaves_the_physics_alone():
    env = TransformedEnv(_full(), MeasurementNoise(0.05, size=2, seed=1))
    plain = _full()
    a = [torch.tensor([[HOVER, 0.3]] * 2)] * 4
    noisy, clean = _run(env, a), _run(plain, a)
    _equal_runs(noisy, clean)
    assert not torch.equal(noisy[-1]["measured_inner_state"], noisy[-1]["inner_state"])


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="time_constant must be finite and >= 0"):
        ActuatorLag(0, time_constant=-1.0, dt=0.05)
    with pytest.raises(ValueError, match="delay must be whole steps"):
        MeasurementDelay(1.5, size=1)
    with pytest.raises(ValueError, match="std must be finite and >= 0"):
        MeasurementNoise(-0.1, size=1)


# ------------------------------------------------------------------ the deployed closed loop
@pytest.mark.parametrize("plant", [QUAD, CART], ids=["quadrotor", "motor_cart"])
def test_no_deployment_and_a_nominal_one_are_the_closed_loop_bit_for_bit(plant):
    env, il = plant.env_config(noise_std=0.1), plant.inner_loop_config()
    acts = _actions(plant, env, (4,), 20)
    ref = _run(plant.closed_loop_env(env, il, (4,), _gains(plant, (4,)), seed=3), acts)
    for dep in (Deployment(), Deployment(params=plant.params(env)),
                Deployment(actuator_lag=0.0, measurement_delay=0, measurement_noise=0.0)):
        cl = plant.closed_loop_env(env, il, (4,), _gains(plant, (4,)), seed=3, deployment=dep)
        _equal_runs(_run(cl, acts), ref, ("outer_state", "inner_state", "plant_action",
                                          "reward", "cost"))


def test_a_fixed_mass_is_the_physics_with_that_mass_behind_the_nominal_controller():
    """Deployment(params=QuadrotorParams(mass=1.2)) against "the same plant built with those
    values", built here by hand: a ``FullQuadrotorEnv`` whose physics has mass 1.2 kg (thrust
    bounds ``1.2 g ± dF_max``), behind the PD loop and filter designed from the NOMINAL model
    (inertia 0.02, feed-through offset the nominal hover thrust ``1.0 g``, so ``F = 1.0 g +
    dF``) -- the controller does not know the mass. Every step must agree bit for bit."""
    n = 5
    heavy = QuadrotorParams(mass=1.2)
    dep = Deployment(params=heavy)
    assert dep.loop_changes(QUAD.params(ENV)) == ("params.mass",)
    cl = QUAD.closed_loop_env(ENV, LOOP, (n,), _gains(QUAD, (n,)), seed=7, deployment=dep)
    base = FullQuadrotorEnv(batch_size=[n], params=heavy, seed=7)
    law = PDController(torch.full((n,), 6.0), torch.full((n,), 0.7), inertia=0.02,
                       position_index=[0], rate_index=[1])
    loop = InnerLoop(law, QUAD.reduced_action_spec(ENV, (n,)), reference_index=[1],
                     control_index=[1], tracked_index=[0], feedthrough_offset=HOVER,
                     controller_keys=["reference_rate_estimate"])
    by_hand = ClosedLoopEnv(base, loop, ReferenceRateFilter([1], dt=0.05, time_constant=0.1))
    acts = _actions(QUAD, ENV, (n,), 40)
    got, want = _run(cl, acts), _run(by_hand, acts)
    _equal_runs(got, want, ("outer_state", "inner_state", "plant_action", "reward", "cost"))
    # and the mass reached the physics: the nominal loop flies it differently
    nominal = _run(QUAD.closed_loop_env(ENV, LOOP, (n,), _gains(QUAD, (n,)), seed=7), acts)
    assert not torch.equal(got[-1]["outer_state"], nominal[-1]["outer_state"])


def test_per_env_masses_are_each_env_with_its_own_mass():
    masses = torch.tensor([0.8, 1.0, 1.2])
    dep = Deployment(params=QuadrotorParams(mass=masses))
    cl = QUAD.closed_loop_env(ENV, LOOP, (3,), _gains(QUAD, (3,)), seed=0, deployment=dep)
    acts = _actions(QUAD, ENV, (3,), 20)
    batched = _run(cl, acts)
    for b, m in enumerate(masses):
        one = QUAD.closed_loop_env(ENV, LOOP, (1,), _gains(QUAD, (1,)), seed=0,
                                   deployment=Deployment(params=QuadrotorParams(mass=float(m))))
        td = one.reset(TensorDict({"outer_state": _first_state(cl, b)}, [1]))
        single = _run(one, [a[b:b + 1] for a in acts], td)
        assert torch.equal(single[-1]["outer_state"][0], batched[-1]["outer_state"][b])


def _first_state(env, b):
    """The outer state env.reset() (seeded) starts row ``b`` from."""
    fresh = QUAD.closed_loop_env(ENV, LOOP, env.batch_size, _gains(QUAD, env.batch_size),
                                 seed=0)
    return fresh.reset()["outer_state"][b:b + 1]


def test_a_fixed_lag_is_the_closed_loop_with_that_lag_inserted_by_hand():
    """Deployment(actuator_lag=0.04) against the nominal closed loop with an ``ActuatorLag`` of
    0.04 s on the pitch moment (the plant input the PD loop drives) inserted by hand before the
    loop: bit for bit; and on the cart (the motor command)."""
    for plant in (QUAD, CART):
        env, il = plant.env_config(), plant.inner_loop_config()
        cl = plant.closed_loop_env(env, il, (4,), _gains(plant, (4,)), seed=1,
                                   deployment=Deployment(actuator_lag=0.04))
        by_hand = plant.closed_loop_env(env, il, (4,), _gains(plant, (4,)), seed=1)
        by_hand.insert_transform(0, ActuatorLag(plant.physics.control_index,
                                                time_constant=0.04, dt=0.05))
        acts = _actions(plant, env, (4,), 30)
        got, want = _run(cl, acts), _run(by_hand, acts)
        _equal_runs(got, want, ("outer_state", "inner_state", "actuator_state", "reward"))
        nominal = _run(plant.closed_loop_env(env, il, (4,), _gains(plant, (4,)), seed=1), acts)
        assert not torch.equal(got[-1]["inner_state"], nominal[-1]["inner_state"])


def test_delay_and_noise_make_the_loop_read_the_measurement():
    dep = Deployment(measurement_delay=torch.tensor([0, 1, 2, 1]), measurement_noise=0.01)
    cl = QUAD.closed_loop_env(ENV, LOOP, (4,), _gains(QUAD, (4,)), seed=2, deployment=dep)
    assert cl.inner_loop.inner_state_key == "measured_inner_state"
    check_env_specs(cl)
    assert tensor_step(cl, compile=True) is None  # its generator cannot be traced
    # the eager tensor step draws the same noise from the same generator: env.step bit for bit
    # (two fresh envs: check_env_specs drew from cl's generator)
    cl, twin = (QUAD.closed_loop_env(ENV, LOOP, (4,), _gains(QUAD, (4,)), seed=2,
                                     deployment=dep) for _ in range(2))
    stepper = tensor_step(twin)
    assert stepper is not None
    td, td_twin = cl.reset(), twin.reset()
    carry = stepper.carry(td_twin)
    assert torch.equal(carry["measured_inner_state"], td["measured_inner_state"])
    for a in _actions(QUAD, ENV, (4,), 10):
        td = cl.step(td.set("action", a))
        carry, out, _ = stepper(carry, a)
        for k in ("outer_state", "inner_state", "measured_inner_state", "measurement_buffer"):
            assert torch.equal(carry[k], td["next", k]), k
        assert torch.equal(out["reward"], td["next", "reward"])
        td = td["next"]
    assert not torch.equal(carry["measured_inner_state"], carry["inner_state"])
    assert set(dep.loop_changes()) == {"measurement_delay", "measurement_noise"}
    delayed = QUAD.closed_loop_env(ENV, LOOP, (4,), _gains(QUAD, (4,)), seed=2,
                                   deployment=Deployment(measurement_delay=1))
    stepper = tensor_step(delayed)  # delay and lag run on the tensor step, bit for bit
    assert stepper is not None
    td = delayed.reset()
    carry = stepper.carry(td)
    for a in _actions(QUAD, ENV, (4,), 10):
        td = delayed.step(td.set("action", a))
        carry, out, _ = stepper(carry, a)
        assert torch.equal(carry["outer_state"], td["next", "outer_state"])
        assert torch.equal(carry["measured_inner_state"], td["next", "measured_inner_state"])
        td = td["next"]


def test_the_generic_full_env_is_the_quadrotor_full_env():
    low, high = QUAD.plant_input_bounds(ENV, LOOP, QUAD.params(ENV))
    a, b = FullEnv(QUAD.physics, low, high, task=QUAD.task.goal, seed=0), _full(1)
    assert torch.equal(a.action_spec.space.low, b.action_spec.space.low)
