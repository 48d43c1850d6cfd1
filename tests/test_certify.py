"""``cascade_rl.certify`` and certified training: delta_R arithmetic, tables, clear refusals."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from policy_helpers import compose_eval, save_test_policy, small_train_cfg

from cascade_rl.certify import run_from_config
from cascade_rl.config import ConfigError, TrainConfig
from cascade_rl.config.settings import compose, to_settings
from cascade_rl.safety import certified_delta_r
from cascade_rl.safety.certify import (
    TABLE_COLUMNS,
    certify_pair,
    certify_rows,
    pair_message,
    summary_message,
)

#: the quadrotor's gains, in the order of its rows and tables
GAINS = ("omega_n", "zeta")

#: hand-made terms of one pair: L = 0.5 / rad, alpha = 0.8, beta = 1, e0 = 0.01 rad, D = 0.1 rad
ROW = {"omega_n": 6.0, "zeta": 0.7, "diverged": False, "bound_reason": "ok",
       "L": 0.5, "alpha_fit": 0.8, "beta_fit": 1.0, "e0": 0.01, "D": 0.1,
       "L_P": 0.25, "alpha": 0.5, "beta": 2.0, "e0_P": 0.04, "c_e": 0.5,
       "reduced_failure_probability": 0.01, "failure_probability": 0.02}


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory) -> Path:
    return save_test_policy(tmp_path_factory.mktemp("policy") / "policy.pt")


def test_delta_r_arithmetic_on_hand_made_terms():
    # fitted: L/(1-alpha) = 2.5; e0 term 2.5 * 0.01 = 0.025, D term 2.5 * 1 * 0.1 = 0.25
    c = certify_pair(ROW, 0.3, "fitted")
    assert math.isclose(c["e0_term"], 0.025) and math.isclose(c["D_term"], 0.25)
    assert math.isclose(c["transfer_term"], 0.275)
    assert math.isclose(c["delta_R"], 0.3 - 0.275) and c["feasible"]
    assert c["dominant"] == "D" and c["reason"] == "ok"
    assert c["certified"]  # the measured reduced failure 0.01 <= delta_R = 0.025
    # analytic: L_P/(1-alpha) = 0.5; e0_P term 0.5 * 0.04 = 0.02, D term 0.5 * 2 * 0.1 = 0.1
    a = certify_pair(ROW, 0.3, "analytic")
    assert math.isclose(a["transfer_term"], 0.12) and math.isclose(a["delta_R"], 0.18)
    assert a["certified"]  # 0.01 <= 0.18
    # the same number as the library's certified_delta_r
    lib = certified_delta_r(0.3, 0.5, 0.8, 1.0, 0.01, 0.1)
    assert math.isclose(float(lib.delta_r), c["delta_R"])
    # e0 dominates when D is small
    small_d = certify_pair({**ROW, "D": 0.001}, 0.3, "fitted")
    assert small_d["dominant"] == "e0" and math.isclose(small_d["delta_R"], 0.3 - 2.5 * 0.011)


def test_certified_flag_needs_reduced_failure_below_delta_r():
    c = certify_pair({**ROW, "reduced_failure_probability": 0.02}, 0.3, "fitted")
    assert c["feasible"] and c["certified"]  # 0.02 <= 0.025
    c = certify_pair({**ROW, "reduced_failure_probability": 0.03}, 0.3, "fitted")
    assert c["feasible"] and not c["certified"]
    msg = pair_message({**ROW, **{f"fitted_{k}": v for k, v in c.items()},
                        "reduced_failure_probability": 0.03}, 0.3, "fitted", GAINS)
    assert "not yet certified" in msg and "lagrangian.delta=0.025" in msg


@pytest.mark.parametrize("target", [0.2, 0.275, 0.01])
def test_impossible_target_is_a_message_not_a_negative_delta(target):
    res = certify_rows([ROW], target, gain_names=GAINS)
    pair = res["pairs"][0]
    assert pair["fitted_delta_R"] is None and not pair["fitted_feasible"]
    assert pair["fitted_reason"] == "bound is non-positive"
    msg = pair_message(pair, target, "fitted", GAINS)
    assert "no positive delta_R" in msg and "dominated by the reference-variation term" in msg
    assert "-0." not in msg  # never a negative tolerance
    summary = res["summary"]["fitted"]
    assert summary["delta_R"] is None and not summary["feasible"]
    assert "IMPOSSIBLE" in summary_message({"fitted": summary}, target, GAINS)


def test_no_noise_contraction_saturation_divergence_reasons():
    no_noise = certify_pair({**ROW, "L": None, "L_P": None}, 0.3, "fitted", l_unit=0.5)
    assert no_noise["dominant"] == "L" and no_noise["delta_R"] is None
    # L = l_unit / sigma: the transfer term (0.5 / sigma) * 0.11 / (1 - 0.8) <= 0.3 needs
    # sigma >= 0.5 * 0.55 / 0.3
    assert math.isclose(no_noise["noise_std_for_target"], 0.5 * 0.55 / 0.3)
    msg = pair_message({**ROW, **{f"fitted_{k}": v for k, v in no_noise.items()}}, 0.3, "fitted",
                       GAINS)
    assert "L is infinite" in msg and "env.noise_std > 0" in msg
    assert certify_pair({**ROW, "alpha_fit": None}, 0.3, "fitted")["dominant"] == "alpha"
    sat = {**ROW, "bound_reason": "pitch moment saturated (linear certificate does not apply)"}
    assert certify_pair(sat, 0.3, "analytic")["dominant"] == "saturation"
    assert certify_pair(sat, 0.3, "fitted")["feasible"]  # the fit does not assume linearity
    div = certify_pair({**ROW, "diverged": True}, 0.3, "analytic")
    assert div["dominant"] == "divergence" and not div["feasible"]


def test_grid_delta_r_is_the_smallest_and_needs_every_pair():
    rows = [ROW, {**ROW, "omega_n": 2.0, "D": 0.05}]
    s = certify_rows(rows, 0.3, gain_names=GAINS)["summary"]["fitted"]
    assert math.isclose(s["delta_R"], 0.025) and s["feasible_pairs"] == 2
    rows.append({**ROW, "omega_n": 3.0, "D": 1.0})  # transfer term 2.525 > 0.3
    s = certify_rows(rows, 0.3, gain_names=GAINS)["summary"]["fitted"]
    assert s["delta_R"] is None and s["feasible_pairs"] == 2 and s["worst"]["omega_n"] == 3.0


def test_certify_on_a_tiny_grid_writes_its_table(tmp_path, policy_file, capsys):
    cfg = compose_eval("certify", [f"policy={policy_file}", "env.max_steps=20",
                                   "eval.num_initial_states=16",
                                   "gains={omega_n: [2, 6], zeta: [0.5]}",
                                   "env.noise_std=2.0", "target_delta=0.9"])
    assert run_from_config(cfg, tmp_path) == 0
    with open(tmp_path / "certify.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["omega_n"], r["zeta"]) for r in rows] == [("2", "0.5"), ("6", "0.5")]
    assert list(rows[0]) == ["omega_n", "zeta", *TABLE_COLUMNS]
    doc = json.loads((tmp_path / "certify.json").read_text())
    assert doc["target_delta"] == 0.9 and doc["settings"]["noise_std"] == 2.0
    assert len(doc["pairs"]) == 2 and set(doc["summary"]) == {"analytic", "fitted"}
    for p in doc["pairs"]:
        for route in ("analytic", "fitted"):
            d_r = p[f"{route}_delta_R"]
            assert d_r is None or 0 < d_r <= 0.9
            if p[f"{route}_transfer_term"] is not None and d_r is not None:
                assert math.isclose(d_r, 0.9 - p[f"{route}_transfer_term"], rel_tol=1e-9)
    out = capsys.readouterr().out
    assert "delta_R" in out and "wrote" in out


def test_certify_default_pair_from_inner_loop_and_bad_values(tmp_path, policy_file, capsys):
    base = [f"policy={policy_file}", "env.max_steps=10", "eval.num_initial_states=16"]
    cfg = compose_eval("certify", base + ["inner_loop.omega_n=4", "inner_loop.zeta=0.3"])
    assert run_from_config(cfg, tmp_path / "a") == 0
    doc = json.loads((tmp_path / "a" / "certify.json").read_text())
    assert [(p["omega_n"], p["zeta"]) for p in doc["pairs"]] == [(4.0, 0.3)]
    assert "L is infinite" in doc["messages"][0]  # noise 0 by default
    for bad in ("target_delta=1.5", "gains={omega_n: []}", "target_delta=0",
                "gains={omega_n: [0]}", "gains={k_p: [1]}"):
        assert run_from_config(compose_eval("certify", base + [bad]), tmp_path / "b") == 2
        assert "invalid config value" in capsys.readouterr().err
    assert not (tmp_path / "b" / "certify.json").exists()


def _small_train(**over) -> TrainConfig:
    return small_train_cfg(**{"algo.epochs": 1, "eval.num_initial_states": 16, **over})


def test_certified_training_without_noise_refuses_at_once():
    cfg = compose("train", ["safety.target_delta=0.1", "logger=none"])
    with pytest.raises(ConfigError, match="L of Theorem 1 is infinite"):
        to_settings(cfg, TrainConfig)
    from cascade_rl.training.certified import check_certifiable

    with pytest.raises(ConfigError, match="env.noise_std > 0"):
        check_certifiable(_small_train(**{"safety.target_delta": 0.1}))


def test_certified_training_rounds_are_logged(tmp_path):
    from cascade_rl.training.certified import run_certified

    cfg = _small_train(**{"safety.target_delta": 0.99, "safety.rounds": 2,
                          "safety.round_iterations": 1, "safety.route": "fitted",
                          "env.noise_std": 5.0, "algo.early_stop": False,
                          "safety.gains": {"zeta": [0.5, 0.7]}})
    summary = run_certified(cfg, tmp_path)
    doc = json.loads((tmp_path / "rounds.json").read_text())
    assert doc["status"] in ("certified", "impossible", "round_limit")
    assert summary["status"] == doc["status"] and 1 <= len(doc["rounds"]) <= 2
    assert doc["gains"] == [{"omega_n": 6.0, "zeta": 0.5}, {"omega_n": 6.0, "zeta": 0.7}]
    first = doc["rounds"][0]
    assert first["delta"] == pytest.approx(0.025) and (tmp_path / "round_0" / "policy.pt").exists()
    for key in ("reduced_failure_probability", "D_max_over_gains", "transfer_term_max",
                "delta_R", "certified", "messages"):
        assert key in first
    if len(doc["rounds"]) == 2:  # continued: tightened to delta_R when it was smaller
        d_r = first["delta_R"]
        assert doc["rounds"][1]["delta"] == pytest.approx(min(0.025, d_r))
        assert doc["rounds"][1]["iteration"] == first["iteration"] + 1
    assert (tmp_path / "policy.pt").exists() and (tmp_path / "metrics.json").exists()
