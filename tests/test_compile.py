"""The tensor step (``TensorStep``), its compiled form, the deferred finite checks, the
preallocated training collector, stock observation transforms after the tensor step, and the
``compile`` config switch.

Compiled steps equal the eager ones within float32 rounding (``ATOL``/``RTOL`` below, stated in
``docs/performance.md``); the eager tensor step and the collector are bit-identical to
``env.step`` and TorchRL's ``Collector``.
"""

import pytest
import torch
from policy_helpers import small_train_cfg
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector

from cascade_rl.config import ConfigError
from cascade_rl.config.settings import compose_settings
from cascade_rl.envs import TensorStep, tensor_step
from cascade_rl.evaluation.rollout import evaluation_initial_states, rollout_records
from cascade_rl.plants import get_plant
from cascade_rl.plants.quadrotor import (
    QuadrotorParams,
    ReducedQuadrotorEnv,
    make_closed_loop_env,
)
from cascade_rl.training.collect import EpisodeCollector
from cascade_rl.training.trainer import PPOLagrangianTrainer

#: compiled vs eager, float32 (the compiler may fuse and reorder the same operations)
ATOL, RTOL = 1e-5, 1e-5
QUAD = get_plant("quadrotor")


def closed(noise=0.0, n=4):
    return make_closed_loop_env(n, omega_n=torch.linspace(3.0, 9.0, n), zeta=0.6, seed=0,
                                noise_std=noise)


def reduced(noise=0.0, n=4):
    return ReducedQuadrotorEnv(batch_size=[n], seed=0, params=QuadrotorParams(noise_std=noise))


def actions(n=4, steps=6):
    g = torch.Generator().manual_seed(3)
    return [torch.rand(n, 2, generator=g) * 1.2 - 0.6 for _ in range(steps)]


def run_env(env, acts):
    env.set_seed(7)
    td, outs = env.reset(), []
    for a in acts:
        td = env.step(td.set("action", a))["next"]
        outs.append(td)
    return outs


def run_tensor_step(env, step, acts):
    env.set_seed(7)
    carry, outs = step.carry(env.reset()), []
    for a in acts:
        carry, out, bad = step(carry, a)
        outs.append(({**carry, **out}, bad))
    return outs


@pytest.mark.parametrize("make", [closed, reduced, lambda: closed(0.3), lambda: reduced(0.3)],
                         ids=["closed", "reduced", "closed_noise", "reduced_noise"])
def test_eager_tensor_step_is_bit_identical_to_env_step(make):
    env = make()
    acts = actions()
    ref = run_env(env, acts)
    got = run_tensor_step(env, TensorStep(env), acts)
    for td, (out, bad) in zip(ref, got):
        assert not bool(bad)
        for k, v in out.items():
            assert torch.equal(v, td.get(k)), k


@pytest.mark.slow
@pytest.mark.parametrize("make", [lambda: closed(0.3), reduced], ids=["closed_noise", "reduced"])
def test_compiled_step_equals_eager_within_tolerance(make):
    env = make()
    acts = actions()
    ref = run_env(env, acts)
    step = TensorStep(env, compile=True)  # fullgraph=True: a graph break would raise
    got = run_tensor_step(env, step, acts)
    for td, (out, bad) in zip(ref, got):
        assert not bool(bad)
        for k, v in out.items():
            torch.testing.assert_close(v, td.get(k), atol=ATOL, rtol=RTOL)


@pytest.mark.slow
def test_closed_loop_step_traces_without_graph_breaks():
    env = closed(0.3)
    step = TensorStep(env)
    carry = step.carry(env.reset())
    noise = [torch.zeros(4, 2)]  # the compiled step's pre-drawn process noise
    explained = torch._dynamo.explain(step._step)(carry, torch.zeros(4, 2), noise)
    assert explained.graph_break_count == 0 and explained.graph_count == 1


def test_unsupported_env_has_no_tensor_step():
    from torchrl.envs import StepCounter, TransformedEnv

    assert tensor_step(TransformedEnv(reduced(), StepCounter())) is None
    with pytest.raises(ValueError, match="does not support"):
        TensorStep(TransformedEnv(reduced(), StepCounter()))


class NaNWhenClimbing(nn.Module):
    """Thrust +1 N (``v_z`` grows by 0.05 m/s a step from rest); a NaN action for env 1 once its
    ``v_z`` passes 0.175 m/s, i.e. from step 4 on (a function of the observation only, as the
    deferred check's rerun needs)."""

    def forward(self, obs):
        a = torch.zeros(*obs.shape[:-1], 2)
        a[..., 0] = 1.0
        a[1, 0] = torch.where(obs[1, 3] > 0.175, float("nan"), 1.0)
        return a


@pytest.mark.slow
@pytest.mark.parametrize("compile", [False, True], ids=["eager", "compiled"])
def test_deferred_check_names_the_first_bad_env_and_step(compile):
    env = reduced(n=3)
    policy = TensorDictModule(NaNWhenClimbing(), ["observation"], ["action"])
    at_rest = torch.tensor([[5.0, 0.0, 5.0, 0.0]]).expand(3, 4)
    with pytest.raises(ValueError, match=r"non-finite action at env indices \[\[1\]\] "
                                         r"\(showing up to 8\) at step 4$"):
        rollout_records(env, policy, at_rest, plant=QUAD, steps=8, compile=compile)


def test_deferred_check_names_a_diverging_state():
    env = make_closed_loop_env(2, torch.tensor([6.0, 100.0]), torch.tensor([0.7, 0.0]),
                               moment_max=1e38, max_steps=60, seed=0)
    policy = TensorDictModule(lambda o: torch.zeros(*o.shape[:-1], 2) + 0.1, ["observation"],
                              ["action"])
    with pytest.raises(ValueError, match=r"non-finite (state 'inner_state' after step|action) "
                                         r"at env indices \[\[1\]\].* at step \d+$"):
        rollout_records(env, policy, evaluation_initial_states(QUAD, 2), plant=QUAD)


@pytest.mark.slow
def test_compiled_rollout_records_equal_eager():
    n = 6
    env = closed(n=n)
    policy = TensorDictModule(lambda o: torch.stack([o[..., 1] * 0.5, -0.05 * o[..., 0]], -1),
                              ["observation"], ["action"])
    ics = evaluation_initial_states(QUAD, n)
    eager = rollout_records(env, policy, ics, plant=QUAD, steps=30)
    compiled = rollout_records(env, policy, ics, plant=QUAD, steps=30, compile=True)
    for k, v in eager.items():
        torch.testing.assert_close(compiled[k], v, atol=ATOL, rtol=RTOL)


@pytest.mark.parametrize("over", [{}, {"shaping.lookahead": 1.0, "shaping.goal_coeff": 0.2}],
                         ids=["plain", "shaped"])
def test_episode_collector_is_bit_identical_to_torchrl_collector(over, tmp_path):
    trainer = PPOLagrangianTrainer(small_train_cfg(**over), tmp_path)
    assert isinstance(trainer.collector, EpisodeCollector)
    theirs = iter(Collector(trainer.env, trainer.actor, frames_per_batch=trainer.frames_per_batch,
                            total_frames=-1, reset_at_each_iter=True,
                            auto_register_policy_transforms=False))
    for k in range(2):
        trainer._seed_iteration(k)
        a = next(theirs)
        after_a = torch.rand(3)
        trainer._seed_iteration(k)
        b = trainer.collector.collect()
        assert torch.equal(torch.rand(3), after_a)  # the same global random draws were made
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        for key in a.keys(True, True):
            x, y = a.get(key), b.get(key)
            assert x.dtype == y.dtype and torch.equal(x, y), key


@pytest.mark.slow
def test_compile_switch_is_typed_and_trains(tmp_path):
    for name in ("train", "sweep", "transfer", "certify"):
        assert compose_settings(name, []).compile is False
        assert compose_settings(name, ["compile=true"]).compile is True
        with pytest.raises(ConfigError, match="compile"):
            compose_settings(name, ["compile=sometimes"])
    eager = PPOLagrangianTrainer(small_train_cfg(), tmp_path / "a")
    fast = PPOLagrangianTrainer(small_train_cfg(compile=True), tmp_path / "b")
    assert fast.collector.stepper.compiled and not eager.collector.stepper.compiled
    m_eager, m_fast = eager.step(), fast.step()
    for k in ("train/episode_return", "train/episode_cost", "train/discounted_cost"):
        assert m_fast[k] == pytest.approx(m_eager[k], rel=1e-4, abs=1e-5), k


# --------------------------------------------------------- stock observation transforms
def _obs_norm():
    from torchrl.envs import ObservationNorm

    return ObservationNorm(loc=torch.tensor([4.0, 0.5, 5.0, -0.5]),
                           scale=torch.tensor([3.0, 2.0, 4.0, 1.5]), in_keys=["observation"])


def _vec_norm():
    from torchrl.envs import VecNorm

    return VecNorm(in_keys=["observation"], new_api=True)  # statistics updated at every step


def _stock(make, stock):
    """``make()``'s env with the stock observation transforms ``stock()`` appended, as TorchRL's
    PPO recipe wraps its env (an outer ``TransformedEnv``, unwrapped into one ``Compose``)."""
    from torchrl.envs import Compose, TransformedEnv

    return TransformedEnv(make(), Compose(*(s() for s in stock)), auto_unwrap=True)


STOCK = {"obs_norm": (_obs_norm,), "vec_norm": (_vec_norm,), "both": (_obs_norm, _vec_norm)}


@pytest.mark.parametrize("stock", list(STOCK), ids=list(STOCK))
@pytest.mark.parametrize("make", [closed, lambda: closed(0.3), reduced],
                         ids=["closed", "closed_noise", "reduced"])
def test_tensor_step_serves_stock_observation_transforms_bit_identically(make, stock):
    """Twin envs (the stock transforms keep running statistics): one steps through env.step,
    the other through its TensorStep; three episodes of 4 steps, each from a fresh reset."""
    theirs, mine = _stock(make, STOCK[stock]), _stock(make, STOCK[stock])
    step = tensor_step(mine)
    assert step is not None and len(step.stock) == len(STOCK[stock])
    theirs.set_seed(7)
    mine.set_seed(7)
    acts = actions(steps=12)
    for episode in range(3):
        td, ref = theirs.reset(), mine.reset()
        assert torch.equal(td["observation"], ref["observation"])
        carry = step.carry(ref)
        for a in acts[4 * episode:4 * episode + 4]:
            td = theirs.step(td.set("action", a))["next"]
            carry, out, bad = step(carry, a)
            assert not bool(bad)
            assert torch.equal(out["observation"], td["observation"])
            assert not torch.equal(out["observation"], mine.base_env._observe(
                {k: carry[k] for k in mine.base_env.state_dims}))  # normalized indeed
            for k, v in {**carry, **out}.items():
                assert torch.equal(v, td.get(k)), k


def test_stock_transform_on_a_key_the_step_does_not_output_has_no_tensor_step():
    from torchrl.envs import ObservationNorm, TransformedEnv, VecNorm

    odd = ObservationNorm(loc=0.0, scale=2.0, in_keys=["reward"])
    assert tensor_step(TransformedEnv(reduced(), odd)) is None
    stateless = VecNorm(in_keys=["observation"], new_api=True, stateful=False)
    assert tensor_step(TransformedEnv(reduced(), stateless)) is None


def test_episode_collector_serves_stock_observation_transforms(tmp_path):
    """The collector on the trainer's env plus ObservationNorm and VecNorm equals TorchRL's
    Collector on a twin env, batch for batch."""
    from torchrl.envs import Compose, TransformedEnv

    def env_of(trainer):
        return TransformedEnv(trainer.env, Compose(_obs_norm(), _vec_norm()), auto_unwrap=True)

    a, b = (PPOLagrangianTrainer(small_train_cfg(), tmp_path / n) for n in "ab")
    env_a, env_b = env_of(a), env_of(b)
    mine = EpisodeCollector(env_b, b.actor)
    theirs = iter(Collector(env_a, a.actor, frames_per_batch=a.frames_per_batch,
                            total_frames=-1, reset_at_each_iter=True,
                            auto_register_policy_transforms=False))
    for k in range(2):
        a._seed_iteration(k)
        x = next(theirs)
        b._seed_iteration(k)
        y = mine.collect()
        assert set(x.keys(True, True)) == set(y.keys(True, True))
        for key in x.keys(True, True):
            assert torch.equal(x.get(key), y.get(key)), key
