"""``cascade_rl.report``: one table from a sweep or a transfer multirun, heatmaps, logging."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from policy_helpers import SMALL, compose_eval, save_test_policy

from cascade_rl import report as report_cmd
from cascade_rl.config import LoggerConfig
from cascade_rl.evaluation.grid_rows import diverged_row, grid_keys
from cascade_rl.plants import get_plant
from cascade_rl.plants.quadrotor import QuadrotorEnvConfig, QuadrotorInnerLoopConfig
from cascade_rl.reporting import report
from cascade_rl.sweep import run_from_config as sweep_main

GRID_KEYS = grid_keys(get_plant("quadrotor"))  # the quadrotor's grid row

ROOT = Path(__file__).resolve().parents[1]
#: The heatmaps of a noise-free sweep (every bound vacuous: no bound_heatmap.png).
PNGS = ("certified_heatmap.png", "failure_heatmap.png", "tracking_error_heatmap.png")
GAINS = ["inner_loop.omega_n=2,6", "inner_loop.zeta=0.5"]  # 2 jobs


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory) -> Path:
    return save_test_policy(tmp_path_factory.mktemp("policy") / "policy.pt")


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory, policy_file) -> Path:
    out = tmp_path_factory.mktemp("sweep")
    cfg = compose_eval("sweep", SMALL + [f"policy={policy_file}", "grid.omega_n=[2,6]",
                                         "grid.zeta=[0.5]"])
    assert sweep_main(cfg, out) == 0
    return out


@pytest.fixture(scope="module")
def multirun_dir(tmp_path_factory, policy_file) -> Path:
    """A real Hydra multirun of ``cascade_rl.transfer``: 2 jobs, same grid as ``sweep_dir``."""
    out = tmp_path_factory.mktemp("multirun")
    proc = subprocess.run(
        [sys.executable, "-m", "cascade_rl.transfer", "-m", f"policy={policy_file}", *GAINS,
         *SMALL, f"hydra.sweep.dir={out}"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
        env={**os.environ, "WANDB_MODE": "offline"},
    )
    assert proc.returncode == 0, proc.stderr
    assert len(list(out.rglob("transfer.json"))) == 2
    return out


def _grid(path: Path) -> list[dict]:
    return json.loads(path.read_text())["grid"]


@pytest.mark.slow
def test_report_on_a_sweep_writes_table_and_heatmaps(sweep_dir, tmp_path, capsys):
    assert report_cmd.main([str(sweep_dir), "--output", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert not (tmp_path / "bound_heatmap.png").exists()  # every bound vacuous: one line
    assert "vacuous at every pair (no transition noise" in out and "docs/certify.md" in out
    for name in (*PNGS, "table.csv", "table.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    for name in PNGS:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = json.loads((tmp_path / "table.json").read_text())
    assert table["source"] == "sweep" and table["missing"] == []
    assert table["grid"] == _grid(sweep_dir / "sweep.json")  # same schema and numbers
    assert table["reduced"] == json.loads((sweep_dir / "sweep.json").read_text())["reduced"]
    with open(tmp_path / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == list(GRID_KEYS) and len(rows) == 2
    assert float(rows[0]["failure_probability"]) == table["grid"][0]["failure_probability"]


@pytest.mark.slow
def test_multirun_aggregates_the_same_numbers_as_the_sweep(multirun_dir, sweep_dir, tmp_path):
    assert report_cmd.main([str(multirun_dir), "-o", str(tmp_path)]) == 0
    table = json.loads((tmp_path / "table.json").read_text())
    swept = json.loads((sweep_dir / "sweep.json").read_text())
    assert table["source"] == "multirun" and table["missing"] == [] and table["warnings"] == []
    assert len(table["grid"]) == len(swept["grid"]) == 2
    for got, want in zip(table["grid"], swept["grid"]):
        assert got.keys() == want.keys()
        for k in want:
            if isinstance(want[k], float):
                assert got[k] == pytest.approx(want[k], rel=1e-6, abs=1e-9), k
            else:
                assert got[k] == want[k], k
    assert table["reduced"] == swept["reduced"]
    assert table["settings"]["num_initial_states"] == 16


@pytest.mark.slow
@pytest.mark.parametrize("how", ["job dir deleted", "result deleted, no multirun.yaml"])
def test_multirun_missing_pair_is_named(multirun_dir, tmp_path, capsys, how):
    runs = tmp_path / "runs"
    shutil.copytree(multirun_dir, runs)
    (job,) = [p.parent for p in runs.rglob("transfer.json") if "omega_n=6" in p.parent.name]
    if how == "job dir deleted":  # multirun.yaml still says which pairs were asked for
        shutil.rmtree(job)
    else:  # the job started (its .hydra config is there) but wrote nothing
        (job / "transfer.json").unlink()
        (runs / "multirun.yaml").unlink()
    assert report_cmd.main([str(runs)]) == 0
    out = capsys.readouterr().out
    assert "missing gain pairs (1): (omega_n=6, zeta=0.5)" in out
    table = json.loads((runs / "table.json").read_text())
    assert table["missing"] == [{"omega_n": 6.0, "zeta": 0.5}]
    assert [(r["omega_n"], r["zeta"]) for r in table["grid"]] == [(2.0, 0.5)]
    assert all((runs / name).exists() for name in PNGS)
    incomplete = [w for w in table["warnings"] if "incomplete" in w]
    if how == "job dir deleted":
        assert incomplete == []
    else:  # a killed job: named, not only its pair
        assert incomplete == [f"job {job.relative_to(runs)} is incomplete: it started (its "
                              ".hydra config is there) but wrote no transfer.json and no "
                              "job_failed.json (killed, or still running)"]


def test_empty_or_absent_dir_is_a_clear_error(tmp_path, capsys):
    assert report_cmd.main([str(tmp_path)]) == 2
    assert "nothing to report" in capsys.readouterr().err
    assert report_cmd.main([str(tmp_path / "absent")]) == 2
    assert "no such file or directory" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_heatmaps_with_diverged_missing_and_vacuous_cells(tmp_path):
    kw = {"env": QuadrotorEnvConfig(), "inner_loop": QuadrotorInnerLoopConfig(), "delta": 0.025,
          "margin": 0.2}
    ok = {**diverged_row({"omega_n": 2.0, "zeta": 0.2}, **kw), "diverged": False,
          "failure_probability": 0.1, "safe_probability": 0.9, "tracking_error": 0.01, "bound": 0.5,
          "bound_vacuous": False, "bound_fit": 0.95, "bound_fit_vacuous": False}
    rows = [ok, diverged_row({"omega_n": 6.0, "zeta": 0.2}, **kw),
            {**ok, "zeta": 0.5, "tracking_error": 1e-4}]
    table = report.Table(rows, missing=[{"omega_n": 6.0, "zeta": 0.5}])
    report.plot_heatmap(table, "failure_probability", tmp_path / "f.png", title="t", label="p")
    report.plot_heatmap(table, "tracking_error", tmp_path / "e.png", title="t", label="rad",
                        cmap="viridis", log=True)
    assert report.plot_bound_heatmap(table, tmp_path / "b.png") == tmp_path / "b.png"
    assert all((tmp_path / n).stat().st_size > 0 for n in ("f.png", "e.png", "b.png"))
    vacuous = report.Table([{**r, "bound": None, "bound_fit": None} for r in rows])
    assert report.plot_bound_heatmap(vacuous, tmp_path / "v.png") is None
    assert not (tmp_path / "v.png").exists()
    text = report.format_grid(rows, "failure_probability", "p", table.missing)
    assert "div." in text and "miss" in text


class _Recorder:
    """Stands in for a TensorBoard ``SummaryWriter`` (tensorboard is not installed here)."""

    def __init__(self):
        self.calls = []

    def __getattr__(self, name):
        return lambda *args, **kwargs: self.calls.append((name, args, kwargs))


@pytest.mark.slow
def test_log_report_tensorboard_calls(sweep_dir, tmp_path):
    from torchrl.record.loggers import TensorboardLogger

    report.build_report(sweep_dir, tmp_path)
    logger = object.__new__(TensorboardLogger)  # no writer: record what would be written
    logger.experiment = _Recorder()
    report.log_report(logger, report.collect(sweep_dir),
                      {"failure_heatmap": tmp_path / "failure_heatmap.png"})
    names = [c[0] for c in logger.experiment.calls]
    assert {"add_image", "add_text", "add_scalar"} <= set(names)
    (image,) = [c for c in logger.experiment.calls if c[0] == "add_image"]
    assert image[1][1].ndim == 3 and image[1][1].shape[-1] == 3


@pytest.mark.slow
def test_wandb_offline_run_gets_table_and_images(sweep_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    report.build_report(sweep_dir, tmp_path, logger_cfg=LoggerConfig(backend="wandb"))
    (run,) = (tmp_path / "wandb").glob("offline-run-*")
    media = run / "files" / "media"
    assert len(list((media / "table").rglob("*.table.json"))) == 1
    names = sorted(p.name.split("_")[0] for p in (media / "images").rglob("*.png"))
    assert names == ["certified", "failure", "tracking"]  # no bound panel: all vacuous
    table = json.loads(next((media / "table").rglob("*.table.json")).read_text())
    assert table["columns"] == list(GRID_KEYS) and len(table["data"]) == 2


@pytest.mark.slow
def test_csv_logger_backend(sweep_dir, tmp_path):
    report.build_report(sweep_dir, tmp_path, logger_cfg=LoggerConfig(backend="csv"))
    scalars = tmp_path / "csv" / "report" / "scalars" / "report"
    assert (scalars / "num_pairs.csv").read_text().strip().endswith("2.0")


@pytest.mark.slow
def test_sweep_with_report_true(policy_file, tmp_path):
    cfg = compose_eval("sweep", SMALL + [f"policy={policy_file}", "grid.omega_n=[3]",
                                         "grid.zeta=[0.4]", "report=true", "logger.backend=csv"])
    assert sweep_main(cfg, tmp_path) == 0
    assert all((tmp_path / name).exists() for name in (*PNGS, "table.csv", "sweep.json"))
    assert (tmp_path / "csv" / "report" / "scalars" / "report" / "num_pairs.csv").exists()


@pytest.mark.slow
def test_a_failing_job_does_not_stop_the_multirun(policy_file, tmp_path, capsys):
    """A bad gain in a multirun is refused before any job runs (exit 2, nothing written). A job
    that fails anyway (here: the command line has a Hydra flag besides ``-m``, so the values are
    left to Hydra and checked per job) fails alone: the multirun exits non-zero, the other jobs
    still run, and the report names the failed pair."""
    def multirun(out: Path, *flags: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "cascade_rl.transfer", "-m", *flags, f"policy={policy_file}",
             "inner_loop.omega_n=0,3", "inner_loop.zeta=0.4", *SMALL, f"hydra.sweep.dir={out}"],
            cwd=ROOT, capture_output=True, text=True, timeout=300,
            env={**os.environ, "WANDB_MODE": "offline"},
        )

    refused = multirun(tmp_path / "checked")
    assert refused.returncode == 2
    assert "invalid config value inner_loop.omega_n=0.0" in refused.stderr
    assert not (tmp_path / "checked").exists()
    out = tmp_path / "per_job"
    proc = multirun(out, "--config-name=transfer")
    assert proc.returncode != 0
    assert "invalid config value inner_loop.omega_n=0.0" in proc.stderr
    assert len(list(out.rglob("transfer.json"))) == 1
    assert report_cmd.main([str(out)]) == 0
    assert "missing gain pairs (1): (omega_n=0, zeta=0.4)" in capsys.readouterr().out
