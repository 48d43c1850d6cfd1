"""``cascade_rl.evaluation.gain_grid`` and ``cascade_rl.sweep``: the batched grid, its JSON and
its bounds.

The Theorem-1 algebra itself (step responses, ISS recursion, fits) is tested in
``test_safety.py``; here only what the sweep adds: batching, divergence handling, units of the
reported terms, and the bound against the measured safety.
"""

from __future__ import annotations

import json
import math

import pytest
import torch
from policy_helpers import SMALL, compose_eval, save_test_policy
from tensordict.nn import TensorDictModule

from cascade_rl.config import ConfigError, SweepConfig
from cascade_rl.config.settings import to_settings
from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
from cascade_rl.evaluation.grid_rows import DIVERGED_REASON, grid_keys, pair_keys
from cascade_rl.evaluation.rollout import evaluation_initial_states as _initial_states
from cascade_rl.evaluation.rollout import rollout_records
from cascade_rl.plants import get_plant
from cascade_rl.plants.quadrotor import (
    QuadrotorEnvConfig,
    QuadrotorInnerLoopConfig,
    make_closed_loop_env,
)
from cascade_rl.plants.quadrotor.error_dynamics import analytic_alpha_beta
from cascade_rl.policy.file import load_eval_policy
from cascade_rl.sweep import run_from_config

#: the quadrotor's grid row and per-pair keys
GRID_KEYS, PAIR_KEYS = grid_keys(get_plant("quadrotor")), pair_keys(get_plant("quadrotor"))

QUAD = get_plant("quadrotor")
WN, ZETA = [2.0, 2.0, 6.0, 6.0], [0.2, 0.5, 0.2, 0.5]
ENV = QuadrotorEnvConfig(max_steps=30)


def evaluation_initial_states(n: int) -> torch.Tensor:
    """The quadrotor's N evaluation initial conditions."""
    return _initial_states(QUAD, n)


def gains(omega_n, zeta) -> dict:
    return {"omega_n": list(omega_n), "zeta": list(zeta)}


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    return load_eval_policy(save_test_policy(tmp_path_factory.mktemp("policy") / "policy.pt"))


class ConstantAction(torch.nn.Module):
    """``[dF, theta*]`` fixed: a constant pitch reference (a step from theta_0 = 0 at t = 0)."""

    def __init__(self, action):
        super().__init__()
        self.register_buffer("action", torch.tensor(action))

    def forward(self, observation):
        return self.action.expand(*observation.shape[:-1], 2)


def _constant_policy(theta_ref: float) -> TensorDictModule:
    return TensorDictModule(ConstantAction([0.0, theta_ref]), in_keys=["observation"],
                            out_keys=["action"])


def _same(a: dict, b: dict, tol: float = 1e-6) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], float) and isinstance(b[k], float):
            assert a[k] == pytest.approx(b[k], rel=tol, abs=tol), k
        else:
            assert a[k] == b[k], k


def test_batched_grid_equals_per_pair_runs(policy):
    ics = evaluation_initial_states(16)
    kw = {"env": ENV, "inner_loop": QuadrotorInnerLoopConfig()}
    batched = evaluate_gain_grid(policy, gains(WN, ZETA), ics, **kw)
    assert [list(r) for r in batched] == [list(PAIR_KEYS)] * 4
    assert [(r["omega_n"], r["zeta"]) for r in batched] == list(zip(WN, ZETA))
    for row, w, z in zip(batched, WN, ZETA):
        (single,) = evaluate_gain_grid(policy, gains([w], [z]), ics, **kw)
        _same(row, single)
    # and the figures are not all alike: the grid does resolve the gains
    assert len({r["tracking_error"] for r in batched}) == 4


def test_diverging_pair_is_reported_not_raised(policy):
    ics = evaluation_initial_states(16)
    # a moment limit far above anything physical, so the unstable loop reaches inf/NaN
    inner = QuadrotorInnerLoopConfig(moment_max=1e38)
    env = QuadrotorEnvConfig(max_steps=40)
    unstable = make_closed_loop_env(16, 100.0, 0.0, max_steps=40, moment_max=1e38, seed=0)
    with pytest.raises(ValueError, match="non-finite"):  # it really diverges within T
        rollout_records(unstable, policy, ics, plant=QUAD)
    rows = evaluate_gain_grid(policy, gains([2.0, 100.0, 6.0], [0.5, 0.0, 0.5]), ics, env=env,
                              inner_loop=inner)
    bad = rows[1]
    assert bad["diverged"] and bad["failure_probability"] == 1.0
    assert bad["safe_probability"] == 0.0 and bad["bound_vacuous"] and bad["bound_fit_vacuous"]
    assert bad["bound_reason"] == DIVERGED_REASON and bad["alpha"] is None
    assert not any(isinstance(v, float) and math.isnan(v) for v in bad.values())
    # the other pairs come out as if run without the diverging one
    for row, ref in zip((rows[0], rows[2]), evaluate_gain_grid(
            policy, gains([2.0, 6.0], [0.5, 0.5]), ics, env=env, inner_loop=inner)):
        assert not row["diverged"]
        _same(row, ref)
    # with the default 10 N·m limit the same gains saturate instead: finite, flagged otherwise
    (sat,) = evaluate_gain_grid(policy, gains([100.0], [0.0]), ics, env=env,
                                inner_loop=QuadrotorInnerLoopConfig())
    assert not sat["diverged"] and sat["control_saturated"] and sat["alpha"] is None
    assert sat["max_tracking_error"] > 1.0


def test_constant_reference_terms_and_bound_units():
    """theta* = 0.02 rad from theta_0 = 0: e0 is the step, D = 0, the error envelope is
    c_e alpha^t e0_P, and the reported bound is 1 - delta - L_P/(1-alpha) (e0_P + beta D)."""
    step = 0.02
    ics = evaluation_initial_states(16)
    rows = evaluate_gain_grid(_constant_policy(step), gains([2.0, 6.0, 12.0], [0.2, 0.7, 1.0]), ics,
                              env=QuadrotorEnvConfig(max_steps=30, noise_std=0.3),
                              inner_loop=QuadrotorInnerLoopConfig())
    T = 30
    for r in rows:
        assert r["e0"] == pytest.approx(step, rel=1e-6) and r["D"] == 0.0
        e0_p = r["e0_P"]
        # hold reset: the rate and the filter start at 0, so ||xi_0||_P = sqrt(p11) e0
        cert = analytic_alpha_beta(r["omega_n"], r["zeta"], 0.05, 0.1, margin=0.2)
        assert e0_p == pytest.approx(math.sqrt(cert.p11) * r["e0"], rel=1e-6)
        # |theta_t - theta*| <= c_e ||xi_t||_P <= c_e alpha^t e0_P, so its mean too
        envelope = sum(r["c_e"] * r["alpha"] ** t * e0_p for t in range(T)) / T
        assert r["tracking_error"] <= envelope * (1 + 1e-6)
        assert r["e0"] <= r["c_e"] * e0_p * (1 + 1e-6)
        assert r["L_P"] == pytest.approx(r["L"] * r["c_e"])
        expected = 1 - r["delta_bound"] - r["L_P"] / (1 - r["alpha"]) * (e0_p + r["beta"] * r["D"])
        if r["bound_vacuous"]:
            assert expected <= 0 and r["bound_reason"] == "bound is non-positive"
        else:
            assert r["bound"] == pytest.approx(expected, rel=1e-9)
    assert sum(not r["bound_vacuous"] for r in rows) >= 2


@pytest.mark.parametrize("which", ["perturbed", "constant"])
def test_noisy_bound_never_above_measured_safety(policy, which):
    """With velocity noise L is finite: the bound is computed at every pair, and where it is not
    vacuous it lies below the measured 1 - p_fail. (The measured figure is an N-episode estimate;
    N = 64 keeps its sampling error well under the gaps seen here.)"""
    pol = policy if which == "perturbed" else _constant_policy(0.02)
    rows = evaluate_gain_grid(pol, gains(WN, ZETA), evaluation_initial_states(64),
                              env=QuadrotorEnvConfig(max_steps=30, noise_std=0.3),
                              inner_loop=QuadrotorInnerLoopConfig())
    for r in rows:
        assert r["L"] is not None and math.isfinite(r["L"])
        assert r["bound_reason"] != "no transition noise (L = inf)"
        if not r["bound_vacuous"]:
            assert r["bound"] <= r["safe_probability"]
    if which == "constant":
        assert any(not r["bound_vacuous"] for r in rows)


def test_sweep_cli_writes_documented_schema(tmp_path, policy, capsys):
    path = save_test_policy(tmp_path / "p.pt")
    out = tmp_path / "elsewhere" / "grid.json"
    cfg = compose_eval("sweep", SMALL + [f"policy={path}", "grid.omega_n=[2,6]",
                                         "grid.zeta=[0.2,0.5]", f"output={out}"])
    assert run_from_config(cfg, tmp_path / "run") == 0
    doc = json.loads(out.read_text())
    assert set(doc) == {"settings", "reduced", "grid"}
    s = doc["settings"]
    for key in ("policy", "num_initial_states", "seed", "delta", "noise_std", "horizon",
                "omega_n", "zeta", "num_pairs", "lyapunov_margin", "moment_max"):
        assert key in s, key
    assert s["omega_n"] == [2.0, 6.0] and s["zeta"] == [0.2, 0.5] and s["num_pairs"] == 4
    assert set(doc["reduced"]) == {"failure_probability", "return", "final_distance", "delta",
                                   "meets_delta"}
    assert [list(r) for r in doc["grid"]] == [list(GRID_KEYS)] * 4
    assert [(r["omega_n"], r["zeta"]) for r in doc["grid"]] == list(zip(WN, ZETA))
    out_text = capsys.readouterr().out
    assert "failure probability" in out_text
    # the same numbers as the library call
    joint = 1.0 - 0.05 / 4  # the default region: jointly over the 4 pairs (Bonferroni)
    assert (s["region"], s["correction"], s["design"]) == ("joint", "Bonferroni", "fixed")
    assert s["pair_confidence_level"] == pytest.approx(joint) and s["family_size"] == 4
    assert s["tanh"] == "sigmoid"  # the CLI's default kernel: the library call runs it too
    lib = evaluate_gain_grid(load_eval_policy(path, tanh="sigmoid"), gains(WN, ZETA),
                             evaluation_initial_states(16), env=ENV,
                             inner_loop=QuadrotorInnerLoopConfig(), certify_confidence=joint)
    for row, ref in zip(doc["grid"], lib):
        _same(row, {k: ref[k] for k in GRID_KEYS})
    assert "jointly at 95% over the 4 pairs (Bonferroni" in out_text


@pytest.mark.parametrize("override, key", [
    ("grid.omega_n=[0,2]", "grid.omega_n"), ("grid.zeta=[-1]", "grid.zeta"),
    ("grid.omega_n=[2,2]", "grid.omega_n"), ("grid.omega_n=[]", "grid.omega_n"),
])
def test_sweep_grid_validation(override, key):
    with pytest.raises(ConfigError, match=f"invalid config value {key}="):
        to_settings(compose_eval("sweep", [override]), SweepConfig)


def test_eval_policy_acts_like_the_saved_policy(tmp_path):
    """load_eval_policy drops the unused log-prob: the actions are the same, bit for bit."""
    from tensordict import TensorDict

    from cascade_rl.policy.file import load_policy

    path = save_test_policy(tmp_path / "p.pt")
    obs = TensorDict({"observation": evaluation_initial_states(64)}, [64])
    fast, ref = load_eval_policy(path)(obs.clone()), load_policy(path)(obs.clone())
    assert torch.equal(fast["action"], ref["action"])


def test_same_seed_same_grid_different_seed_differs(policy):
    """Determinism on CPU: with velocity noise on, the seed alone decides the grid."""
    env = QuadrotorEnvConfig(max_steps=30, noise_std=0.3)
    ics = evaluation_initial_states(16)

    def grid(seed):
        return evaluate_gain_grid(policy, gains(WN, ZETA), ics, env=env,
                                  inner_loop=QuadrotorInnerLoopConfig(), seed=seed)

    a, b, c = grid(1), grid(1), grid(2)
    assert a == b
    assert [r["tracking_error"] for r in a] != [r["tracking_error"] for r in c]
