"""Every run's cost bounded before it starts: from the config alone each command
computes its episodes and env-steps (``cascade_rl/config/limits.py``) and refuses, with one
line naming the keys and the figure, a run above ``limits.*``; an extreme target or level is
refused, never an overflow; no division by zero in the certificate's summaries over the whole
allowed range of ``confidence.*`` (property test); ``report --n`` is bounded like
``eval.num_initial_states``.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from policy_helpers import SMALL, SMALL_TRAIN, save_test_policy

from cascade_rl import certify, report, sweep, transfer
from cascade_rl.cli import BadInput
from cascade_rl.config import ConfidenceConfig, ConfigError
from cascade_rl.config.limits import check_cost, run_cost
from cascade_rl.config.settings import compose_settings
from cascade_rl.evaluation.certification import certification_cost, make_plan
from cascade_rl.evaluation.jobs import certificate_settings
from cascade_rl.reporting.console import region_summary
from cascade_rl.safety.sequential import SequentialCertifier

COMMANDS = {"transfer": transfer.command, "sweep": sweep.command, "certify": certify.command}

#: The issue's unbounded or overflowing statements, and what the line must name.
EXTREME = {
    "adaptive 1e-12": (["confidence.design=adaptive", "confidence.target_failure=1e-12"],
                       ["confidence.target_failure=1e-12", "episodes", "limits.max_episodes"]),
    "adaptive 1e-300": (["confidence.design=adaptive", "confidence.target_failure=1e-300"],
                        ["confidence.target_failure=1e-300", "e+30", "limits.max_episodes"]),
    "level 0.999999999999": (["confidence.design=adaptive", "confidence.level=0.999999999999",
                              "confidence.target_failure=1e-9"],
                             ["invalid config value confidence."]),
    "level 1e-300 per pair": (["confidence.level=1e-300", "confidence.region=per_pair"],
                              ["confidence.level=1e-300", "outside [1e-15, 1)"]),
    "level 1 - 1e-16": (["confidence.level=0.9999999999999999"],
                        ["confidence.level=0.9999999999999999", "outside [1e-15, 1)"]),
}


@pytest.mark.parametrize("name", COMMANDS)
@pytest.mark.parametrize("case", list(EXTREME))
def test_an_extreme_statement_is_refused_before_any_work(name, case, tmp_path, capsys):
    overrides, needles = EXTREME[case]
    policy = save_test_policy(tmp_path / "p.pt")
    run_dir = tmp_path / "run"
    with pytest.raises(BadInput):
        COMMANDS[name].precheck([f"policy={policy}", *overrides, f"hydra.run.dir={run_dir}"])
    errors = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, errors
    for needle in needles:
        assert needle in errors[0], (needle, errors[0])
    assert not run_dir.exists()


def test_the_fixed_design_at_1e_300_is_bounded_and_its_summary_has_no_division_by_zero(
        tmp_path, capsys):
    policy = save_test_policy(tmp_path / "p.pt")
    cfg = compose_settings("sweep", [f"policy={policy}", *SMALL, "grid.omega_n=[2,6]",
                                     "grid.zeta=[0.5]", "confidence.target_failure=1e-300",
                                     "workers=1"])
    assert run_cost(cfg)["episodes"] == 16 * 3  # two pairs and the reduced model
    doc = sweep.run(cfg, tmp_path, save_and_load(policy, cfg))
    out = capsys.readouterr().out
    assert "eval.num_initial_states >= 3.69e+300 can certify 1e-300" in out, out
    assert not any(r["certified"] for r in doc["grid"])


def save_and_load(policy, cfg):
    from cascade_rl.policy.file import load_eval_policy

    return load_eval_policy(policy, "cpu", env=cfg.env)


def test_a_limit_can_be_raised_on_purpose():
    hard = ["confidence.design=adaptive", "confidence.target_failure=1e-6"]
    with pytest.raises(ConfigError, match=r"7\.62e\+08 episodes .* limits\.max_episodes=1e\+08"):
        compose_settings("sweep", hard)
    cfg = compose_settings("sweep", [*hard, "limits.max_episodes=1e9",
                                     "limits.max_env_steps=1e12"])
    assert 7.6e8 < check_cost(cfg)["episodes"] < 7.7e8


def test_a_training_above_the_limits_is_refused_naming_its_keys():
    with pytest.raises(ConfigError, match=r"algo\.iterations=1000000: the run needs about "
                                          r"1\.68e\+10 env-steps .*limits\.max_env_steps"):
        compose_settings("train", ["algo.iterations=1000000"])
    assert compose_settings("train", SMALL_TRAIN).limits.max_env_steps == 1e10


@pytest.mark.parametrize("key, value", [("limits.max_episodes", "0"),
                                        ("limits.max_env_steps", "nan")])
def test_a_bad_limit_is_one_named_error(key, value):
    with pytest.raises(ConfigError, match=rf"{key}="):
        compose_settings("sweep", [f"{key}={value}"])


def test_report_n_is_bounded_like_eval_num_initial_states(tmp_path, capsys):
    (tmp_path / "0" / ".hydra").mkdir(parents=True)
    (tmp_path / "0" / ".hydra" / "hydra.yaml").write_text("hydra:\n  job:\n    name: train\n")
    assert report.main([str(tmp_path), "--n", "100000000"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: invalid value --n=100000000: allowed an integer in [1, 1000000] "
                   "(eval.num_initial_states' range)"]
    assert not (tmp_path / "seeds.json").exists()


# ----------------------------------------------------------------- property: no overflow
levels = st.one_of(st.floats(0, 1, exclude_min=True, exclude_max=True),
                   st.sampled_from([1e-300, 5e-324, 1e-16, 0.5, 0.95, 1 - 1e-12, 1 - 1e-15,
                                    0.9999999999999999]))
targets = st.one_of(st.floats(0, 1, exclude_min=True, exclude_max=True),
                    st.sampled_from([5e-324, 1e-300, 1e-12, 1e-3, 0.5, 0.9999999999999999]))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True)  # the same examples on every run: CI repeats itself
@given(level=levels, target=targets, region=st.sampled_from(["joint", "per_pair"]),
       design=st.sampled_from(["fixed", "adaptive"]), rounds=st.integers(1, 100),
       first=st.integers(1, 10**7), share=st.floats(0, 1, exclude_min=True),
       pairs=st.integers(1, 400), n=st.integers(1, 10**6))
@example(level=1e-16, target=5e-324, region="per_pair", design="adaptive", rounds=1, first=1,
         share=1.0, pairs=8, n=1)  # once an OverflowError (an int episode count no float holds)
def test_every_allowed_statement_is_refused_or_planned_and_summarised(
        level, target, region, design, rounds, first, share, pairs, n):
    conf = ConfidenceConfig(level=level, target_failure=target, region=region, design=design,
                            rounds=rounds, first_round=first, final_share=share)
    try:
        conf.check("confidence")
    except ConfigError:
        return  # outside the allowed range: refused by the schema
    cfg = _FakeSweep(conf, pairs, n)
    try:
        cost = check_cost(cfg, certification_cost)
    except ConfigError as err:
        line = str(err)  # one named line: the statement's key, or a limit and its figure
        assert line.startswith("invalid config value confidence.") or (
            line.startswith("invalid config value ") and "above limits.max_" in line), line
        return
    assert math.isfinite(cost["episodes"]) and cost["episodes"] <= 1e8
    plan = make_plan(conf, pairs, n)  # the plan the run would make: no overflow
    assert plan.max_episodes * pairs <= 1e8
    if plan.max_episodes <= 20_000:
        c = SequentialCertifier(plan)  # its decision thresholds
        assert len(c.thresholds) == plan.rounds
    s = {**certificate_settings(conf, pairs), "gain_names": ["a", "b"],
         "certificate": {"sizes": list(plan.sizes)}}
    rows = [{"a": 1.0, "b": 2.0, "certified": False, "refuted": False, "failure_count": 0,
             "failure_upper": 1.0, "certificate_episodes": plan.sizes[-1] if design == "adaptive"
             else n}]
    assert "certified region: 0 of 1 pairs" in region_summary(s, rows)


class _FakeSweep:
    """The parts of a validated sweep config that its cost reads (no plant needed)."""

    def __init__(self, conf, pairs: int, n: int):
        from cascade_rl.config.limits import LimitsConfig

        self.confidence, self.limits, self.report = conf, LimitsConfig(), False
        self.grid = {"a": list(range(pairs)), "b": [0.0]}
        self.eval = type("E", (), {"num_initial_states": n})()
        self.env = type("Env", (), {"max_steps": 1})()
        self.shard = None
