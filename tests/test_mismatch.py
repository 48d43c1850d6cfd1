"""The declared mismatch (issue 27): its config, validation, sampler and the ladder's table."""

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
