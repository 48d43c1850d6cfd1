"""``cascade_rl.transfer``: one gain pair, its JSON, and clean failures on bad inputs."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from policy_helpers import SMALL, compose_eval, save_test_policy

from cascade_rl.evaluation.grid_rows import pair_keys
from cascade_rl.io import atomic_save
from cascade_rl.plants import get_plant
from cascade_rl.safety import lipschitz_tv
from cascade_rl.transfer import run_from_config

PAIR_KEYS = pair_keys(get_plant("quadrotor"))  # the quadrotor's per-pair keys

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory) -> Path:
    return save_test_policy(tmp_path_factory.mktemp("policy") / "policy.pt")


def _transfer(tmp_path: Path, overrides: list[str]) -> tuple[int, dict | None]:
    code = run_from_config(compose_eval("transfer", SMALL + overrides), tmp_path)
    out = tmp_path / "transfer.json"
    return code, json.loads(out.read_text()) if out.exists() else None


def test_transfer_writes_settings_and_pair(tmp_path, policy_file, capsys):
    code, doc = _transfer(tmp_path, [f"policy={policy_file}", "inner_loop.omega_n=6",
                                     "inner_loop.zeta=0.5"])
    assert code == 0 and doc is not None
    result, settings = doc["result"], doc["settings"]
    assert list(result) == list(PAIR_KEYS)
    assert (result["omega_n"], result["zeta"]) == (6.0, 0.5)
    assert settings["policy"] == str(policy_file.resolve())
    assert settings["num_initial_states"] == 16 and settings["horizon"] == 30
    assert settings["cost_margin"] == 0.0 and settings["noise_std"] == 0.0
    assert 0.0 <= result["failure_probability"] <= 1.0 and not result["diverged"]
    assert result["failure_probability"] + result["safe_probability"] == pytest.approx(1.0)
    assert result["tracking_error"] > 0 and result["e0"] > 0 and result["D"] > 0
    # deterministic dynamics: L = inf -> written as null, both bounds vacuous with the reason
    assert result["L"] is None and result["bound"] is None and result["bound_vacuous"]
    assert result["bound_reason"] == result["bound_fit_reason"] == "no transition noise (L = inf)"
    assert "omega_n=6 zeta=0.5" in capsys.readouterr().out


def test_noise_std_makes_L_finite(tmp_path, policy_file):
    code, doc = _transfer(tmp_path, [f"policy={policy_file}", "env.noise_std=0.05"])
    assert code == 0
    result = doc["result"]
    assert result["L"] == pytest.approx(float(lipschitz_tv(0.05, 9.81 + 5.0, 0.05, 1.0)),
                                        rel=1e-6)
    assert result["L_P"] == pytest.approx(result["L"] * result["c_e"])
    assert result["bound_reason"] != "no transition noise (L = inf)"
    assert doc["settings"]["noise_std"] == 0.05


@pytest.mark.slow
def test_cost_margin_of_the_env_is_ignored(tmp_path, policy_file):
    base = [f"policy={policy_file}", "inner_loop.omega_n=3", "inner_loop.zeta=0.3"]
    _, plain = _transfer(tmp_path / "a", base)
    _, margin = _transfer(tmp_path / "b", base + ["env.cost_margin=2.0"])
    assert plain["result"] == margin["result"]


@pytest.mark.parametrize("make_bad, message", [
    (lambda p: None, "checkpoint not found"),
    (lambda p: p.write_text("not a torch file"), "cannot read checkpoint"),
    (lambda p: atomic_save({"weights": torch.zeros(3)}, p), "not a cascade_rl policy file"),
    (lambda p: atomic_save({"format": "cascade_rl.policy/1", "spec": {"bogus": 1},
                            "state_dict": {}}, p), "cannot build a policy"),
])
def test_bad_policy_file_is_a_clear_error_and_writes_nothing(tmp_path, capsys, make_bad,
                                                             message):
    bad = tmp_path / "bad.pt"
    make_bad(bad)
    code, doc = _transfer(tmp_path / "run", [f"policy={bad}"])
    err = capsys.readouterr().err
    assert code == 2 and doc is None
    assert message in err and str(bad) in err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("override, key", [
    ("inner_loop.omega_n=0", "inner_loop.omega_n"),
    ("inner_loop.omega_n=5000", "inner_loop.omega_n"),
    ("inner_loop.zeta=-0.1", "inner_loop.zeta"),
    ("inner_loop.moment_max=0", "inner_loop.moment_max"),
    ("lyapunov_margin=0", "lyapunov_margin"),
])
def test_out_of_range_value_is_a_clear_error(tmp_path, policy_file, capsys, override, key):
    code, doc = _transfer(tmp_path, [f"policy={policy_file}", override])
    err = capsys.readouterr().err
    assert code == 2 and doc is None
    assert f"invalid config value {key}=" in err and "allowed" in err


@pytest.mark.slow
def test_cli_exit_code_and_nothing_partial(tmp_path):
    run_dir = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "cascade_rl.transfer", f"policy={tmp_path / 'missing.pt'}",
         f"hydra.run.dir={run_dir}", *SMALL],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
        env={**os.environ, "WANDB_MODE": "offline"},
    )
    assert proc.returncode == 2
    assert "checkpoint not found" in proc.stderr and "missing.pt" in proc.stderr
    assert not (run_dir / "transfer.json").exists()
    assert not list(run_dir.glob(".transfer.json.*"))  # no temporary file left behind either


def test_json_is_strict(tmp_path, policy_file):
    """No NaN/Infinity tokens: non-finite numbers are null."""
    _transfer(tmp_path, [f"policy={policy_file}", "inner_loop.omega_n=40", "inner_loop.zeta=1"])
    text = (tmp_path / "transfer.json").read_text()
    doc = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON token {c}"))
    assert doc["result"]["alpha"] is None  # this loop does not contract: alpha = inf -> null
    assert doc["result"]["bound_reason"].startswith("no contraction")
    assert all(v is None or not isinstance(v, float) or math.isfinite(v)
               for v in doc["result"].values())
