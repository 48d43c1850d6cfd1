"""Reports that survive damaged inputs: the per-seed report and the sweep report
validate every file they read; a damaged job is one ``skipped:`` line naming the file and the
field and the table is made from the others (and says so); a policy path read from a job's
config is resolved inside its job dir or refused; a tampered ``sweep.json`` certificate
(negative episodes, certified and refuted at once, counts above the episodes, a bound that does
not match the counts, junk plan sizes) is refused naming the field.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from cli_helpers import tiny_sweep_doc
from omegaconf import OmegaConf
from policy_helpers import SMALL_TRAIN, save_test_policy

from cascade_rl import report
from cascade_rl.config.settings import compose, compose_settings
from cascade_rl.reporting import seeds
from cascade_rl.reporting.table import ReportError, collect

#: The judgement's sweep: a 2 x 1 grid, 30 steps (n = 16 initial conditions).
JUDGE = ["--sweep", "grid.omega_n=[2,6]", "--sweep", "grid.zeta=[0.5]", "--sweep",
         "env.max_steps=30"]

SUMMARY = {"train_seconds": 1.5, "iterations": 2, "frames": 160, "trained_at": None}


def _job(root: Path, name: str, seed: int, *, summary=SUMMARY, config: str | None = None,
         hydra: str = "hydra:\n  job:\n    name: train\n", overrides: str | None = None) -> Path:
    job = root / name
    (job / ".hydra").mkdir(parents=True)
    cfg = OmegaConf.to_yaml(compose("train", [*SMALL_TRAIN, f"seed={seed}"]))
    (job / ".hydra" / "config.yaml").write_text(cfg if config is None else config)
    (job / ".hydra" / "hydra.yaml").write_text(hydra)
    (job / ".hydra" / "overrides.yaml").write_text(overrides or f"- seed={seed}\n")
    (job / "summary.json").write_text(summary if isinstance(summary, str)
                                      else json.dumps(summary))
    save_test_policy(job / "policy.pt", seed=seed)
    return job


def _config_with(job_seed: int, /, **changes) -> str:
    cfg = compose("train", [*SMALL_TRAIN, f"seed={job_seed}"])
    for key, value in changes.items():
        OmegaConf.update(cfg, key, value)
    return OmegaConf.to_yaml(cfg)


#: Each damaged job: how it is damaged, and what its skipped line must name.
DAMAGED = {
    "summary NaN": (dict(summary='{"train_seconds": NaN, "iterations": 2}'),
                    ["summary.json", "train_seconds=nan"]),
    "summary 1e308": (dict(summary={**SUMMARY, "train_seconds": 1e308}),
                      ["summary.json", "train_seconds=1e+308"]),
    "summary a list": (dict(summary="[1, 2]"), ["summary.json", "a mapping is needed"]),
    "summary without train_seconds": (dict(summary={"iterations": 2}),
                                      ["summary.json", "train_seconds=None"]),
    "trained_at beyond iterations": (dict(summary={**SUMMARY, "trained_at": 9}),
                                     ["summary.json", "trained_at=9"]),
    "garbled config.yaml": (dict(config="seed: [1\n"), ["config.yaml", "not a readable YAML"]),
    "garbled overrides.yaml": (dict(overrides="- [\n"), ["overrides.yaml", "not a readable"]),
    "overrides not strings": (dict(overrides="- 1\n- 2\n"), ["overrides.yaml", "list of"]),
    "output outside the job": (dict(config=_config_with(7, output="../../../good.pt")),
                               ["config.yaml", "output='../../../good.pt'", "inside the job"]),
    "goal_radius nan": (dict(config=_config_with(8, **{"eval.goal_radius": math.nan})),
                        ["config.yaml", "eval.goal_radius=nan"]),
    "seed negative": (dict(config=_config_with(9, **{"seed": -3})), ["config.yaml", "seed=-3"]),
}
#: hydra.yaml damages: the job cannot tell it is a training job.
HYDRA = {"garbled hydra.yaml": ("hydra: [\n", ["hydra.yaml", "not a readable YAML"]),
         "no job name": ("hydra:\n  job: {}\n", ["hydra.yaml", "hydra.job.name"])}


@pytest.fixture(scope="module")
def damaged(tmp_path_factory):
    root = tmp_path_factory.mktemp("multirun")
    good = [_job(root, "0", 0), _job(root, "1", 1)]
    names = {}
    for i, (case, (kw, _)) in enumerate({**DAMAGED}.items()):
        names[case] = _job(root, str(10 + i), 10 + i, **kw)
    for i, (case, (text, _)) in enumerate(HYDRA.items()):
        names[case] = _job(root, str(50 + i), 50 + i, hydra=text)
    (root / "good.pt").write_bytes((good[0] / "policy.pt").read_bytes())  # the outside policy
    # a kept judgement that does not validate is judged again
    (good[1] / seeds.JUDGEMENT_FILE).write_text('{"key": {}, "reduced_failure": NaN}')
    return root, good, names


def test_a_damaged_job_is_one_skipped_line_and_the_table_is_made_from_the_others(damaged,
                                                                                 capsys):
    root, good, names = damaged
    assert report.main([str(root), "--n", "16", *JUDGE]) == 0
    out = capsys.readouterr().out
    doc = json.loads((root / "seeds.json").read_text())
    assert [r["seed"] for r in doc["rows"]] == [0, 1]
    assert f"the table is made from 2 jobs: {len(names)} skipped" in out
    skipped = {m["job"]: m["why"] for m in doc["missing"] if m.get("skipped")}
    assert len(skipped) == len(names)
    for case, (_, needles) in {**DAMAGED, **HYDRA}.items():
        why = skipped[str(names[case])]
        assert "\n" not in why
        for needle in needles:
            assert needle in why, (case, needle, why)
        assert f"skipped: job {names[case]}: {why}" in out
    assert "judgement.json: reduced_failure=nan: every number must be finite; judged again" \
        in out
    kept = json.loads((good[1] / seeds.JUDGEMENT_FILE).read_text())
    assert math.isfinite(kept["reduced_failure"])


def test_no_readable_job_is_one_error(tmp_path, capsys):
    _job(tmp_path, "0", 0, summary="[1]")
    rows, missing = seeds.seed_rows(tmp_path, compose_settings, n=4)
    assert rows == [] and missing[0]["skipped"]


# ------------------------------------------------------------------------ the sweep report
@pytest.fixture(scope="module")
def sweep_doc():
    return tiny_sweep_doc()


def _tampered(doc, change):
    doc = json.loads(json.dumps(doc))
    change(doc)
    return doc


def _row(i):
    def edit(**kw):
        return lambda d: d["grid"][i].update(kw)
    return edit


TAMPERED = {
    "negative episodes": (_row(0)(certificate_episodes=-5), "certificate_episodes=-5"),
    "certified and refuted": (_row(0)(certified=True, refuted=True),
                              "certified and refuted are both true"),
    "failures 1e30": (_row(0)(failure_count=1e30), "failure_count=1e+30"),
    "failures above the episodes": (_row(0)(failure_count=17), "failure_count=17"),
    "certified with bound 0.5": (_row(0)(certified=True, failure_upper=0.5), "certified=True"),
    "bound of other counts": (_row(0)(failure_upper=0.0123), "failure_upper=0.0123"),
    "level out of range": (lambda d: d["settings"].update(pair_confidence_level=1.5),
                           "settings.pair_confidence_level=1.5"),
    "adaptive junk sizes": (lambda d: d["settings"].update(
        design="adaptive", certificate={"sizes": [5, 3], "alphas": [0.1, 0.1]}),
        "settings.certificate.sizes=[5, 3]"),
}


@pytest.mark.parametrize("case", list(TAMPERED))
def test_a_tampered_sweep_certificate_is_refused_naming_the_field(sweep_doc, case, tmp_path,
                                                                  capsys):
    change, needle = TAMPERED[case]
    (tmp_path / "sweep.json").write_text(json.dumps(_tampered(sweep_doc, change)))
    with pytest.raises(ReportError, match="sweep.json"):
        collect(tmp_path)
    assert report.main([str(tmp_path)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]
    assert len(err) == 1 and needle in err[0] and "sweep.json" in err[0], (needle, err)
    assert not (tmp_path / "table.json").exists()


@pytest.mark.parametrize("k, n, alpha", [(99, 100, 1.0101010101010112e-05), (1, 100, 1e-5),
                                         (59, 100, 1e-5), (7, 7693, 4.5e-4), (0, 76959, 4.5e-4)])
def test_a_true_bound_near_1_at_a_strict_level_is_accepted(k, n, alpha):
    """The row check recomputes a bound's tail in float64: the 1e-3 adaptive sweep's refuted
    (2, 0.2) pair, 99 of 100 failures at look 1 (alpha 1.01e-5), bound 0.99999990, was refused
    as "not the Clopper-Pearson bound" (u rounded to float32 moved the tail by 18 %)."""
    from cascade_rl.safety.certificate_rows import certificate_problem
    from cascade_rl.safety.confidence import clopper_pearson_upper, decision_thresholds

    u = float(clopper_pearson_upper(k, n, 1.0 - alpha))
    k_cert, k_ref = decision_thresholds(n, 1e-3, alpha)
    settings = {"design": "adaptive", "target_failure": 1e-3,
                "certificate": {"sizes": [n], "alphas": [alpha]}}
    row = {"certified": k <= k_cert, "refuted": k >= k_ref, "certificate_episodes": n,
           "failure_count": k, "failure_upper": u}
    assert certificate_problem(row, settings) is None
    row["failure_upper"] = u * (1 - 1e-3) if k < n else u  # another bound: still refused
    assert "not the Clopper-Pearson bound" in (certificate_problem(row, settings) or "")


def test_the_untampered_sweep_is_reported(sweep_doc, tmp_path):
    (tmp_path / "sweep.json").write_text(json.dumps(sweep_doc))
    assert len(collect(tmp_path).rows) == len(sweep_doc["grid"])
