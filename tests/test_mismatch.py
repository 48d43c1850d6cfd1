"""The declared mismatch: its config, validation, sampler and the ladder's table."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from cascade_rl.config.checks import ConfigError
from cascade_rl.config.mismatch import MismatchConfig
from cascade_rl.config.settings import compose_settings
from cascade_rl.plants import get_plant
from cascade_rl.plants.mismatch import (
    MISMATCH_BOUND_REASON,
    draw_deployment,
    refuse_bounds,
    resolve_mismatch,
    take_deployment,
)

Q = get_plant("quadrotor")


def test_flight_is_the_declared_default_mismatch():
    s = compose_settings("sweep", ["mismatch=flight"])
    d = resolve_mismatch(Q, s.env, s.mismatch)
    assert [(p.name, p.low, p.high) for p in d.params] == [
        ("mass", pytest.approx(0.8), pytest.approx(1.2)),
        ("inertia", pytest.approx(0.016), pytest.approx(0.024))]
    assert d.actuator_lag == (0.02, 0.02) and d.measurement_noise == (0.01, 0.01)
    assert d.measurement_delay == (0, 0) and not d.nominal
    assert "mass ~ U[0.8, 1.2] kg (nominal ±20 %)" in d.describe()
    assert resolve_mismatch(Q, s.env, compose_settings("sweep").mismatch).nominal


@pytest.mark.parametrize("overrides, key", [
    (["mismatch.params.mass={low:0,high:1.2}"], "mismatch.params.mass"),  # zero mass
    (["mismatch.params.mass={low:-1,high:1.2}"], "mismatch.params.mass"),  # negative mass
    (["mismatch.params.mass=-0.1"], "mismatch.params.mass"),
    (["mismatch.params.mass=1.5"], "mismatch.params.mass"),  # reaches a negative mass
    (["mismatch.actuator_lag=-0.01"], "mismatch.actuator_lag"),
    (["mismatch.actuator_lag=[0.04,0.02]"], "mismatch.actuator_lag"),
    (["mismatch.measurement_delay=1.5"], "mismatch.measurement_delay"),
    (["mismatch.measurement_delay=[0,0.5]"], "mismatch.measurement_delay"),
    (["mismatch.measurement_noise=-1"], "mismatch.measurement_noise"),
    (["+mismatch.params.wingspan=0.1"], "mismatch.params.wingspan"),  # unknown name
    (["+mismatch.params.gravity=0.1"], "mismatch.params.gravity"),  # declared fixed
    (["mismatch.params={mass:{low:1}}"], "mismatch.params.mass"),
])
def test_a_bad_distribution_is_one_named_line(overrides, key):
    with pytest.raises(ConfigError, match=rf"^invalid config value {key}="):
        compose_settings("sweep", ["mismatch=flight", *overrides])


def test_every_varying_parameter_at_once_is_relative_only():
    env = compose_settings("sweep").env
    d = resolve_mismatch(Q, env, MismatchConfig(params={"*": 0.1}))
    assert [p.name for p in d.params] == ["mass", "inertia"]  # noise_std: nominal 0, left out
    with pytest.raises(ConfigError, match=r"^invalid config value mismatch.params.\*="):
        resolve_mismatch(Q, env, MismatchConfig(params={"*": {"low": 1, "high": 2}}))


def test_every_command_refuses_a_bad_distribution_before_any_work(tmp_path):
    """exit 2, one line, nothing written (the run dir is not created)."""
    run_dir = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "cascade_rl.sweep", "policy=missing.pt", "mismatch=flight",
         "mismatch.params.mass={low:0,high:1}", f"hydra.run.dir={run_dir}"],
        capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(
        "error: invalid config value mismatch.params.mass="), proc.stderr
    assert "physical range (0, inf) kg" in lines[0]
    assert not run_dir.exists()


def test_domain_randomisation_draws_the_model_parameters_only():
    t = compose_settings("train", ["experiment=randomised"])
    assert t.domain_randomisation.params == {"mass": 0.2, "inertia": 0.2}
    with pytest.raises(ConfigError, match="^invalid config value domain_randomisation.actuator"):
        compose_settings("train", ["mismatch@domain_randomisation=flight"])
    assert compose_settings("train").domain_randomisation == MismatchConfig()


def test_draws_are_iid_within_range_and_reproducible():
    s = compose_settings("sweep", ["mismatch=flight", "mismatch.measurement_delay=[0,1]"])
    dist = resolve_mismatch(Q, s.env, s.mismatch)
    a = draw_deployment(Q, dist, (4000,), torch.Generator().manual_seed(5), env=s.env)
    b = draw_deployment(Q, dist, (4000,), torch.Generator().manual_seed(5), env=s.env)
    c = draw_deployment(Q, dist, (4000,), torch.Generator().manual_seed(6), env=s.env)
    m = a.params.mass
    assert torch.equal(m, b.params.mass) and not torch.equal(m, c.params.mass)
    assert float(m.min()) >= 0.8 and float(m.max()) <= 1.2
    assert abs(float(m.mean()) - 1.0) < 0.01  # uniform on [0.8, 1.2]: std of mean 0.0018
    assert abs(float(torch.corrcoef(torch.stack([m, a.params.inertia]))[0, 1])) < 0.06
    assert set(a.measurement_delay.tolist()) == {0, 1}
    assert float(a.params.gravity) == pytest.approx(9.81)  # not drawn: the nominal value
    # a component's draws do not depend on what else varies (the ladder's coupling)
    only_mass = resolve_mismatch(Q, s.env, MismatchConfig(params={"mass": 0.2}))
    d = draw_deployment(Q, only_mass, (4000,), torch.Generator().manual_seed(5), env=s.env)
    assert torch.equal(d.params.mass, m)
    # a block's rows of a round's draw
    idx = torch.tensor([3, 0, 3])
    t = take_deployment(a, idx)
    assert torch.equal(t.params.mass, m[idx]) and torch.equal(t.actuator_lag, a.actuator_lag[idx])


def test_refused_bounds_name_the_mismatch():
    s = compose_settings("sweep", ["mismatch=flight"])
    dist = resolve_mismatch(Q, s.env, s.mismatch)
    rows = [{"bound": 0.9, "bound_vacuous": False, "bound_reason": "ok", "bound_fit": 0.8,
             "bound_fit_vacuous": False, "bound_fit_reason": "ok"}]
    out = refuse_bounds(rows, dist)
    assert out[0]["bound"] is None and out[0]["bound_fit"] is None and out[0]["bound_vacuous"]
    assert out[0]["bound_reason"].startswith(MISMATCH_BOUND_REASON)
    assert "mass, inertia, actuator lag, measurement noise" in out[0]["bound_reason"]
    nominal = resolve_mismatch(Q, s.env, MismatchConfig())
    assert refuse_bounds(rows, nominal) == rows


# ------------------------------------------------------------------------------ the sweep path
SMALL_GRID = ["grid.omega_n=[2,6]", "grid.zeta=[0.5]", "env.max_steps=40",
              "eval.num_initial_states=6"]


def _sweep_settings(policy, overrides):
    return compose_settings("sweep", [f"policy={policy}", *SMALL_GRID, *overrides])


def test_a_degenerate_distribution_is_the_plant_built_with_its_values(tmp_path):
    """One fixed mass (1.2 kg) and one fixed lag, through the config, draw_deployment and the
    sweep path, give the closed loop of the plant built with those values."""
    from cascade_rl.evaluation import jobs
    from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
    from cascade_rl.evaluation.rollout import evaluation_initial_states, rollout_records
    from cascade_rl.plants.deployment import Deployment
    from cascade_rl.plants.mismatch import expand_deployment
    from cascade_rl.plants.quadrotor.physics import QuadrotorParams
    from cascade_rl.policy.file import load_eval_policy
    from tests.policy_helpers import save_test_policy

    path = save_test_policy(tmp_path / "p.pt")
    policy = load_eval_policy(path, "cpu")
    s = _sweep_settings(path, ["mismatch.name=fixed", "mismatch.actuator_lag=0.03",
                               "mismatch.params={mass:{low:1.2,high:1.2}}"])
    fixed = Deployment(params=QuadrotorParams(mass=1.2), actuator_lag=0.03)
    n, gains = 6, {"omega_n": torch.tensor([2.0, 6.0]), "zeta": torch.tensor([0.5, 0.5])}
    drawn = draw_deployment(Q, s.mismatch, (n,), torch.Generator().manual_seed(0), env=s.env)
    assert drawn.params.mass.shape == (n,)
    ics = evaluation_initial_states(Q, n, 2024)
    records = []
    for dep in (expand_deployment(drawn, 2), fixed):
        cl = Q.closed_loop_env(s.env, s.inner_loop, (2, n),
                               {k: v[:, None].expand(2, n) for k, v in gains.items()},
                               seed=0, deployment=dep)
        records.append(rollout_records(cl, policy, ics.expand(2, n, 4), plant=Q, steps=40))
    for k in records[0]:
        assert torch.equal(records[0][k], records[1][k]), k
    # the sweep's rows are those of the plant built with the values
    doc = jobs.sweep(s, tmp_path / "run", policy)
    ref = evaluate_gain_grid(policy, {k: v.tolist() for k, v in gains.items()}, ics,
                             env=s.env, inner_loop=s.inner_loop, deployment=fixed)
    for row, want in zip(doc["grid"], ref):
        for k in ("failure_probability", "tracking_error", "final_distance", "return", "e0",
                  "D"):
            assert row[k] == want[k], k
        assert row["bound"] is None and row["bound_reason"].startswith(MISMATCH_BOUND_REASON)
    assert doc["settings"]["mismatch"]["params"]["mass"]["low"] == pytest.approx(1.2)
    # and the heavier, lagging plant is not the nominal one
    nominal = jobs.sweep(_sweep_settings(path, []), tmp_path / "nominal", policy)
    assert [r["final_distance"] for r in nominal["grid"]] != [
        r["final_distance"] for r in doc["grid"]]
    assert nominal["settings"]["mismatch"]["nominal"]


def test_the_adaptive_rounds_draw_each_episodes_plant_reproducibly():
    from cascade_rl.evaluation.certification import round_draws

    s = compose_settings("sweep", ["mismatch=flight"])
    dist = resolve_mismatch(Q, s.env, s.mismatch)
    a = round_draws(Q, 50, 7, 2, mismatch=dist, env=s.env)
    b = round_draws(Q, 50, 7, 2, mismatch=dist, env=s.env)
    c = round_draws(Q, 50, 7, 3, mismatch=dist, env=s.env)
    nominal = round_draws(Q, 50, 7, 2)
    assert torch.equal(a.initial_states, nominal.initial_states)  # the ICs unchanged
    assert nominal.deployment is None
    assert torch.equal(a.deployment.params.mass, b.deployment.params.mass)
    assert not torch.equal(a.deployment.params.mass, c.deployment.params.mass)
    part = a.take(torch.tensor([4, 1]))
    assert torch.equal(part.deployment.params.inertia, a.deployment.params.inertia[[4, 1]])


def test_certify_refuses_a_mismatch():
    with pytest.raises(ConfigError, match="^invalid config value mismatch='flight': allowed none"):
        compose_settings("certify", ["mismatch=flight"])


def test_the_ladder_on_a_tiny_grid(tmp_path):
    import json

    from cascade_rl.config.settings import compose
    from cascade_rl.ladder import run_from_config
    from tests.policy_helpers import save_test_policy

    path = save_test_policy(tmp_path / "p.pt")
    cfg = compose("ladder", [f"policy={path}", *SMALL_GRID,
                             "levels=[{name:none},{name:lag,actuator_lag:0.04,"
                             "params:{mass:0.3}}]"])
    assert run_from_config(cfg, tmp_path / "run") == 0
    doc = json.loads((tmp_path / "run" / "ladder.json").read_text())
    assert [lv["name"] for lv in doc["levels"]] == ["none", "lag"]
    assert len(doc["grid"]) == 2 and all(len(r["certified"]) == 2 for r in doc["grid"])
    assert (tmp_path / "run" / "ladder.png").stat().st_size > 10_000
    table = (tmp_path / "run" / "ladder.md").read_text()
    assert "| 1: lag | mass ~ U[0.7, 1.3] kg (nominal ±30 %), actuator lag 0.04 s |" in table
    level1 = json.loads((tmp_path / "run" / "levels" / "01_lag.json").read_text())
    assert level1["settings"]["mismatch"]["name"] == "lag"


def test_the_adaptive_design_under_a_mismatch_is_reproducible(tmp_path):
    """Rounds of fresh (initial condition, plant) draws, measurement noise included (no tensor
    step: env.step), the same counts on a rerun."""
    from cascade_rl.evaluation import jobs
    from cascade_rl.policy.file import load_eval_policy
    from tests.policy_helpers import save_test_policy

    path = save_test_policy(tmp_path / "p.pt")
    policy = load_eval_policy(path, "cpu")
    s = _sweep_settings(path, ["mismatch=flight", "confidence.design=adaptive",
                               "confidence.rounds=2", "confidence.first_round=10"])
    a = jobs.sweep(s, tmp_path / "a", policy)
    b = jobs.sweep(s, tmp_path / "b", policy)
    assert a["settings"]["certificate"]["episodes"] > 0
    assert [r["failure_count"] for r in a["grid"]] == [r["failure_count"] for r in b["grid"]]
    assert a["settings"]["mismatch"]["name"] == "flight"
