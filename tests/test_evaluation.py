"""``cascade_rl.evaluation``: one rollout path for every evaluation, no autograd in its outputs,
and rows keyed by the plant's own gains.

* Every evaluation output is free of autograd, whatever the caller's grad mode and however the
  policy's parameters are set: :func:`~cascade_rl.evaluation.rollout.rollout_records` runs under
  ``torch.inference_mode()``, and the gain grid and the sweep job built on it return plain
  numbers without converting a ``requires_grad`` tensor.
* Training's evaluation (``PPOLagrangianTrainer.evaluate``) and the transfer/sweep's reduced
  model (:func:`~cascade_rl.evaluation.gain_grid.evaluate_reduced`) report the same figures for
  the same policy and initial states.
* Nothing is quadrotor-only: each plant's rows carry exactly its
  :func:`~cascade_rl.evaluation.gain_grid.grid_keys`.
"""

from __future__ import annotations

import contextlib
import warnings

import pytest
import torch

from cascade_rl.config.settings import compose_settings
from cascade_rl.evaluation import jobs
from cascade_rl.evaluation.gain_grid import evaluate_gain_grid, evaluate_reduced
from cascade_rl.evaluation.grid_rows import FIGURE_KEYS, grid_keys
from cascade_rl.evaluation.rollout import evaluation_initial_states, rollout_records
from cascade_rl.plants import BUILTIN, get_plant
from cascade_rl.policy.file import DeterministicPolicy, save_policy
from cascade_rl.policy.network import make_actor
from cascade_rl.training.trainer import PPOLagrangianTrainer

PLANTS = sorted(BUILTIN)
#: a small sweep: 4 initial conditions x 20 steps, 2 x 1 gain pairs from the plant's own grid
N, STEPS = 4, 20
#: tiny training settings (no training is run: only the trainer's evaluation)
SMALL_TRAIN = ["env.num_envs=4", "env.max_steps=20", "algo.iterations=1", "algo.epochs=1",
               "algo.minibatch_size=40", "eval.num_initial_states=8", "eval.every=1",
               "logger=none", "progress=false"]


def _actor(plant, seed: int = 0):
    """An untrained actor for ``plant`` with seeded, perturbed weights (its parameters require
    grad, as a freshly built or trained actor's do) and its ``make_actor`` arguments."""
    low, high = plant.action_bounds(plant.env_config())
    spec = {"action_low": low, "action_high": high, **plant.network_kwargs()}
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        actor = make_actor(**spec)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.5 * torch.randn(p.shape, generator=g))
    return actor, spec


def _policy(plant, seed: int = 0) -> DeterministicPolicy:
    policy = DeterministicPolicy(_actor(plant, seed)[0])
    assert any(p.requires_grad for p in policy.parameters())
    return policy


def _grid(plant) -> dict[str, list[float]]:
    """Two values of the first gain, one of the second: the plant's defaults and a neighbour."""
    first, second = plant.gain_names
    default = plant.gain_values(plant.inner_loop_config())
    return {first: [default[first], 2.0 * default[first]], second: [default[second]]}


def _tensors(obj):
    """Every tensor inside a nested dict / list / tuple."""
    if isinstance(obj, torch.Tensor):
        yield obj
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _tensors(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            yield from _tensors(v)


@contextlib.contextmanager
def _recorded_warnings():
    """Every warning raised inside, torch's warn-once ones included (``"Converting a tensor with
    requires_grad=True to a scalar"`` is warned once per process otherwise)."""
    was = torch.is_warn_always_enabled()
    torch.set_warn_always(True)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield caught
    finally:
        torch.set_warn_always(was)


def _grad_warnings(caught) -> list[str]:
    return [str(w.message) for w in caught if "requires_grad" in str(w.message)]


# ------------------------------------------------------------------ no autograd in the outputs
@pytest.mark.parametrize("name", PLANTS)
def test_rollout_records_are_inference_tensors_with_grad_mode_on(name):
    plant = get_plant(name)
    env_cfg = plant.env_config(max_steps=STEPS)
    policy = _policy(plant)
    ics = evaluation_initial_states(plant, N)
    gains = {k: torch.tensor(v) for k, v in jobs.grid_pairs(_grid(plant)).items()}
    g = len(next(iter(gains.values())))
    reduced = plant.make_reduced_env(env_cfg, N, cost_margin=0.0, seed=0)
    closed = plant.closed_loop_env(env_cfg, plant.inner_loop_config(), (g, N),
                                        {k: v[:, None].expand(g, N) for k, v in gains.items()},
                                        seed=0)
    with torch.enable_grad():
        assert torch.is_grad_enabled()
        records = {
            "reduced": rollout_records(reduced, policy, ics, plant=plant),
            "closed loop": rollout_records(closed, policy, ics.expand(g, N, -1), plant=plant,
                                           gains=gains),
        }
        assert torch.is_grad_enabled()  # the caller's grad mode is left as it was
    assert {"tracking_error", "control", "xi0"} <= set(records["closed loop"])
    for which, rec in records.items():
        grad = [k for k, t in rec.items() if t.requires_grad or t.grad_fn is not None]
        assert grad == [], which
        assert [k for k, t in rec.items() if not t.is_inference()] == [], which


@pytest.mark.parametrize("name", PLANTS)
def test_gain_grid_returns_plain_numbers_without_grad_warnings(name):
    plant = get_plant(name)
    with _recorded_warnings() as caught, torch.enable_grad():
        rows = evaluate_gain_grid(_policy(plant), jobs.grid_pairs(_grid(plant)),
                                  evaluation_initial_states(plant, N),
                                  env=plant.env_config(max_steps=STEPS, noise_std=0.1),
                                  inner_loop=plant.inner_loop_config())
    assert _grad_warnings(caught) == []
    assert len(rows) == 2
    assert list(_tensors(rows)) == []  # plain, JSON-ready numbers
    for row in rows:
        assert all(v is None or isinstance(v, (bool, int, float, str)) for v in row.values())


@pytest.fixture(scope="module", params=PLANTS)
def swept(request, tmp_path_factory):
    """``jobs.sweep`` on a 2 x 1 grid of the plant, run with grad mode on and every warning
    recorded; returns ``(plant, doc, warnings)``."""
    plant = get_plant(request.param)
    out = tmp_path_factory.mktemp(f"sweep_{plant.name}")
    actor, spec = _actor(plant)
    save_policy(actor, out / "policy.pt", spec=spec)  # the settings name and hash the file
    policy = DeterministicPolicy(actor)
    assert any(p.requires_grad for p in policy.parameters())
    grid = [f"grid.{k}=[{','.join(map(str, v))}]" for k, v in _grid(plant).items()]
    cfg = compose_settings("sweep", [f"env={plant.name}", f"env.max_steps={STEPS}",
                                     "env.noise_std=0.1", f"eval.num_initial_states={N}",
                                     f"policy={out / 'policy.pt'}", *grid])
    with _recorded_warnings() as caught, torch.enable_grad():
        doc = jobs.sweep(cfg, out, policy)
    return plant, doc, caught


def test_sweep_job_returns_no_tensors_and_no_grad_warnings(swept):
    _, doc, caught = swept
    assert _grad_warnings(caught) == []
    assert all(not t.requires_grad for t in _tensors(doc))
    assert list(_tensors(doc)) == []  # the document is what sweep.json holds


# ----------------------------------------------------------------- one shared evaluation path
@pytest.mark.parametrize("name", PLANTS)
def test_trainer_evaluate_equals_evaluate_reduced(tmp_path, name):
    """Same policy, same initial states, same env seed (noise on): the trainer's reduced-model
    figures are ``evaluate_reduced``'s."""
    cfg = compose_settings("train", SMALL_TRAIN + [f"env={name}", "env.noise_std=0.1"])
    plant = get_plant(name)
    trainer = PPOLagrangianTrainer(cfg, tmp_path)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():  # an untrained actor barely moves; perturbed, the figures differ
        for p in trainer.actor.parameters():
            p.add_(0.5 * torch.randn(p.shape, generator=g))
    ics = evaluation_initial_states(plant, cfg.eval.num_initial_states, cfg.eval.seed)
    assert torch.equal(trainer.eval_states, ics)
    got = trainer.evaluate()
    want = evaluate_reduced(DeterministicPolicy(trainer.actor), ics, env=cfg.env, seed=cfg.seed,
                            device=cfg.device)
    assert got["eval/p_fail"] == pytest.approx(want["reduced_failure_probability"], abs=1e-7)
    assert got["eval/return"] == pytest.approx(want["reduced_return"], rel=1e-6)
    assert got["eval/final_distance"] == pytest.approx(want["reduced_final_distance"], rel=1e-6)
    assert want["reduced_return"] != 0.0 and want["reduced_final_distance"] > 0.0
    trainer.shutdown()


# --------------------------------------------------------------------- rows keyed by the plant
def test_grid_keys_start_with_the_plants_gains():
    assert grid_keys(get_plant("motor_cart"))[:2] == ("k_p", "k_i")
    assert grid_keys(get_plant("quadrotor"))[:2] == ("omega_n", "zeta")
    for name in PLANTS:
        plant = get_plant(name)
        assert grid_keys(plant) == tuple(plant.gain_names) + FIGURE_KEYS


def test_sweep_rows_have_exactly_the_plants_grid_keys(swept):
    plant, doc, _ = swept
    keys = list(grid_keys(plant))
    assert len(doc["grid"]) == 2
    assert [list(row) for row in doc["grid"]] == [keys] * 2
    assert doc["settings"]["gain_names"] == list(plant.gain_names)
    first, second = plant.gain_names
    grid = _grid(plant)
    assert [(r[first], r[second]) for r in doc["grid"]] == [
        (a, b) for a in grid[first] for b in grid[second]]


# ------------------------------------------------------- the policy on tensors, bit for bit
@pytest.mark.parametrize("name", PLANTS)
def test_rollout_policy_on_tensors_equals_the_module(name):
    """``rollout_records`` runs a make_actor policy (bare or in a policy file's wrapper) on
    tensors: the same records as the module path (an opaque wrapper), bit for bit."""
    from tensordict.nn import TensorDictSequential

    from cascade_rl.policy.deterministic import deterministic_action as _deterministic_action

    plant = get_plant(name)
    torch.manual_seed(1)
    actor = make_actor(*plant.policy_bounds(plant.env_config(), None), **plant.network_kwargs())
    with torch.no_grad():  # a policy that is not the near-hover init: actions reach the bounds
        for q in actor.parameters():
            q.add_(0.5 * torch.randn_like(q))
    ics = evaluation_initial_states(plant, N)
    gains = {k: torch.tensor(v) for k, v in jobs.grid_pairs(_grid(plant)).items()}
    g = len(next(iter(gains.values())))
    env_cfg = plant.env_config(max_steps=STEPS)
    opaque = TensorDictSequential(actor)
    assert _deterministic_action(opaque) is None
    assert _deterministic_action(actor) is not None
    assert _deterministic_action(DeterministicPolicy(actor)) is not None
    for closed in (False, True):
        out = []
        for policy in (opaque, actor, DeterministicPolicy(actor)):
            if closed:
                env = plant.closed_loop_env(
                    env_cfg, plant.inner_loop_config(), (g, N),
                    {k: v[:, None].expand(g, N) for k, v in gains.items()}, seed=0)
                out.append(rollout_records(env, policy, ics.expand(g, N, -1), plant=plant,
                                           gains=gains))
            else:
                env = plant.make_reduced_env(env_cfg, N, cost_margin=0.0, seed=0)
                out.append(rollout_records(env, policy, ics, plant=plant))
        ref = out[0]
        for rec in out[1:]:
            assert set(rec) == set(ref)
            for k in ref:
                assert torch.equal(rec[k], ref[k]), (closed, k)
