"""The per-seed table: presets are ``conf/experiment/``, seeds a Hydra multirun of
``cascade_rl.train`` on the joblib launcher, and ``cascade_rl.report`` on the multirun dir judges
every seed and gives the mean and spread."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from cli_helpers import run_cli
from policy_helpers import SMALL_TRAIN

from cascade_rl import report as report_cmd
from cascade_rl.config.checks import ConfigError
from cascade_rl.config.settings import compose, compose_settings
from cascade_rl.reporting import seeds

ROOT = Path(__file__).resolve().parents[1]
#: the judgement, small: 16 initial conditions x 30 steps on 2 x 2 gain pairs
JUDGE = ["--n", "16", "--sweep", "env.max_steps=30", "--sweep", "grid.omega_n=[2,6]",
         "--sweep", "grid.zeta=[0.5,1.0]"]


@pytest.mark.parametrize("experiment, overrides", [
    ("paper", ["algo=paper", "lagrangian=dual_ascent", "env=quadrotor_paper",
               "actor=full_range", "curriculum=none", "shaping=none", "eval=mean_distance",
               "algo.early_stop=true", "algo.iterations=800"]),
    ("previous_default", ["actor=gentle", "shaping=none", "eval=mean_distance"]),
])
def test_an_experiment_is_its_overrides(experiment, overrides):
    assert compose("train", [f"experiment={experiment}"]) == compose("train", overrides)
    # the command line still wins over the preset
    cfg = compose("train", [f"experiment={experiment}", "algo.iterations=3", "seed=4"])
    assert (cfg.algo.iterations, cfg.seed) == (3, 4)


@pytest.fixture(scope="module")
def multirun(tmp_path_factory) -> Path:
    """Seeds 0 and 1, tiny, two jobs at once on the joblib launcher."""
    out = tmp_path_factory.mktemp("seeds") / "train"
    res = run_cli("cascade_rl.train", ["-m", "seed=0,1", *SMALL_TRAIN, "hydra/launcher=joblib",
                                       "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={out}"],
                  cwd=ROOT)
    assert res.returncode == 0, res.explain()
    assert "Joblib.Parallel(n_jobs=2" in res.stdout + res.stderr
    return out


@pytest.mark.slow
def test_the_report_of_a_seed_multirun_judges_every_seed(multirun, tmp_path):
    assert report_cmd.main([str(multirun), *JUDGE, "--output", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "seeds.json").read_text())
    assert [r["seed"] for r in doc["rows"]] == [0, 1] and doc["missing"] == []
    for r in doc["rows"]:
        summary = json.loads((Path(r["job"]) / seeds.SUMMARY_FILE).read_text())
        assert r["train_seconds"] == summary["train_seconds"] > 0
        assert r["iterations"] == 2 and r["trained_at"] is None  # 2 iterations: not trained
        assert len(r["grid"]) == 4 and 0.0 <= r["reduced_failure"] <= 1.0
        assert r["pairs_failing"] == sum(g["failure_probability"] > 0 for g in r["grid"])
        assert r["pairs_failing_outside"] + r["pairs_failing_inside"] == r["pairs_failing"]
        assert r["task_done"] is False  # an untrained policy ends far from the goal
        assert r["certificate"] == {"region": "joint", "level": 0.95, "target_failure": 0.01,
                                    "pairs": 4, "mismatch": "mismatch=none: the nominal plant "
                                    "(no mismatch)"}  # the sweep config's statement: joint
    assert doc["rows"][0]["grid"] != doc["rows"][1]["grid"]  # two seeds, two policies
    d = [r["D"] for r in doc["rows"]]
    assert doc["stats"]["D"]["mean"] == pytest.approx(sum(d) / 2)
    assert (doc["stats"]["D"]["min"], doc["stats"]["D"]["max"]) == (min(d), max(d))
    assert doc["stats"]["seeds"] == 2 and doc["stats"]["trained_at"]["seeds"] == 0
    table = (tmp_path / "seeds.md").read_text()
    assert table.count("\n| 0 |") == 1 and "transfer holds: 0/2" in table

    # the kept judgements are reused: the same figures, nothing judged again
    kept = {r["job"]: (Path(r["job"]) / seeds.JUDGEMENT_FILE).stat().st_mtime_ns
            for r in doc["rows"]}
    assert report_cmd.main([str(multirun), *JUDGE, "--output", str(tmp_path / "again")]) == 0
    assert json.loads((tmp_path / "again" / "seeds.json").read_text())["rows"] == doc["rows"]
    assert kept == {j: (Path(j) / seeds.JUDGEMENT_FILE).stat().st_mtime_ns for j in kept}
    assert "certified pairs (jointly at 95 %, ≤ 0.01)" in table

    # another statement is judged again, and the table says which one holds
    per_pair = [*JUDGE, "--sweep", "confidence.region=per_pair"]
    assert report_cmd.main([str(multirun), *per_pair, "--output", str(tmp_path / "pp")]) == 0
    rows = json.loads((tmp_path / "pp" / "seeds.json").read_text())["rows"]
    assert {r["certificate"]["region"] for r in rows} == {"per_pair"}
    assert all(r["certified_pairs"] >= j["certified_pairs"] for r, j in zip(rows, doc["rows"]))
    text = (tmp_path / "pp" / "seeds.md").read_text()
    assert "certified pairs (per pair at 95 %, ≤ 0.01)" in text


@pytest.mark.slow
def test_a_seed_without_a_result_is_listed_missing(multirun, tmp_path):
    copy = tmp_path / "train"
    shutil.copytree(multirun, copy)
    (copy / "1" / seeds.SUMMARY_FILE).unlink()
    doc = seeds.report_seeds(copy, compose_settings, n=16, sweep_overrides=JUDGE[3::2])
    assert [r["seed"] for r in doc["rows"]] == [0]
    assert [m["overrides"][0] for m in doc["missing"]] == ["seed=1"]
    assert "unfinished" in doc["missing"][0]["why"] and "missing: job" in (
        copy / "seeds.md").read_text()


@pytest.mark.slow
@pytest.mark.parametrize("args, needles", [
    (["--n", "0"], ["--n=0", "[1, 1000000]"]),
    (["--sweep", "env=motor_cart"], ["env.plant='motor_cart'", "'quadrotor'"]),
    (["--sweep", "grid.omega_n=[0]"], ["grid.omega_n"]),
    (["--logger", "wandb"], ["--logger=wandb", "allowed: none"]),
])
def test_a_bad_report_option_is_one_error_before_any_work(multirun, tmp_path, capsys, args,
                                                          needles):
    copy = tmp_path / "train"
    shutil.copytree(multirun, copy, ignore=shutil.ignore_patterns(seeds.JUDGEMENT_FILE))
    capsys.readouterr()
    assert report_cmd.main([str(copy), *args, "--output", str(tmp_path / "o")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("error: ") and all(n in line for n in needles), line
    assert not (tmp_path / "o").exists()
    assert not list(copy.rglob(seeds.JUDGEMENT_FILE))


def test_a_folder_without_training_jobs_is_not_a_training_multirun(tmp_path):
    (tmp_path / "0" / ".hydra").mkdir(parents=True)
    assert not seeds.is_training_multirun(tmp_path)
    with pytest.raises(ConfigError, match="no cascade_rl.train job"):
        seeds.seed_rows(tmp_path, compose_settings)
