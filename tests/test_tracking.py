"""What the trackers wrote, read back for real: wandb's offline run dir (its ``.wandb`` log and
``files/``) and TensorBoard's event files (with TensorBoard's own reader)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest
import yaml
from policy_helpers import SMALL, compose_eval, save_test_policy
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from wandb_reader import read_wandb_offline_run, wandb_offline_runs

from cascade_rl.config import LoggerConfig, TrainConfig
from cascade_rl.config.settings import compose_settings
from cascade_rl.evaluation.grid_rows import grid_keys
from cascade_rl.plants import get_plant
from cascade_rl.reporting import report
from cascade_rl.sweep import run_from_config as sweep_main
from cascade_rl.tracking import make_logger, wandb_mode
from cascade_rl.training.run import run as train_run

GRID_KEYS = grid_keys(get_plant("quadrotor"))  # the quadrotor's grid row

ROOT = Path(__file__).resolve().parents[1]
TINY_TRAIN = ["env.max_steps=20", "env.num_envs=4", "algo.iterations=2", "algo.epochs=1",
              "algo.minibatch_size=40", "eval.num_initial_states=16", "eval.every=1",
              "progress=false"]
#: the per-iteration metrics the trackers must show (entropy: the Gaussian's log-std, since
#: ``algo.entropy_coeff=0`` computes no ``train/entropy``)
TRAIN_METRICS = ["train/episode_return", "train/episode_cost", "train/violation_rate",
                 "train/lambda", "train/loss_objective", "train/loss_critic", "train/kl_approx",
                 "train/policy_log_std", "time/fps", "eval/p_fail"]
#: a sweep's heatmaps (certified_heatmap: the per-pair confidence bound, in every new sweep)
IMAGES = ["report/certified_heatmap", "report/failure_heatmap", "report/tracking_error_heatmap"]


def _offline_env() -> dict:
    return {**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true"}


def _tiny_train_cfg(backend: str) -> TrainConfig:
    return compose_settings("train", TINY_TRAIN + [f"logger={backend}"])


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
def wandb_train_run(tmp_path_factory) -> Path:
    """``python -m cascade_rl.train`` (the default logger: wandb, offline), 2 iterations."""
    out = tmp_path_factory.mktemp("train_wandb")
    proc = subprocess.run([sys.executable, "-m", "cascade_rl.train", *TINY_TRAIN,
                           f"hydra.run.dir={out}"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, env=_offline_env())
    assert proc.returncode == 0, proc.stderr
    return out


def test_wandb_mode_offline_by_default_and_one_setting_makes_it_live():
    assert wandb_mode("offline", {}) == "offline"
    assert wandb_mode("offline", {"WANDB_MODE": "online"}) == "online"
    assert wandb_mode("online", {"WANDB_MODE": "offline"}) == "online"  # the Makefile's default
    assert wandb_mode("offline", {"WANDB_MODE": "dryrun"}) == "offline"
    assert wandb_mode("disabled", {"WANDB_MODE": "online"}) == "disabled"


@pytest.mark.slow
def test_train_wandb_offline_run_holds_config_and_metrics_history(wandb_train_run):
    (run,) = wandb_offline_runs(wandb_train_run)
    assert run.project == "cascade_rl" and run.job_type == "train" and run.exit_code == 0
    # the full config, as Hydra composed it, plus the job's Hydra context
    composed = yaml.safe_load((wandb_train_run / ".hydra" / "config.yaml").read_text())
    config = dict(run.config)
    hydra = config.pop("hydra")
    assert config == composed
    assert hydra["job_name"] == "train" and hydra["mode"] == "run"
    assert hydra["overrides"] == yaml.safe_load(
        (wandb_train_run / ".hydra" / "overrides.yaml").read_text())
    files = run.path / "files"
    for name in ("config.yaml", "hydra.yaml", "overrides.yaml"):  # saved with the run
        assert f"hydra/{name}" in run.files and not (files / "hydra" / name).is_symlink()
        assert (files / "hydra" / name).read_text() == (
            wandb_train_run / ".hydra" / name).read_text()
    # one history row per iteration with every metric, equal to metrics.json
    history = json.loads((wandb_train_run / "metrics.json").read_text())
    rows = [r for r in run.history if "train/lambda" in r]
    assert len(rows) == len(history) == 2
    for row, want in zip(rows, history):
        assert row["train/step"] == want["iteration"]
        for key in TRAIN_METRICS:
            assert row[key] == pytest.approx(want[key], rel=1e-6), key
    assert run.summary["frames"] == history[-1]["frames"]
    assert run.summary["train/lambda"] == pytest.approx(history[-1]["train/lambda"])


def test_tensorboard_event_files_hold_the_same_scalars(tmp_path):
    cfg = _tiny_train_cfg("tensorboard")
    train_run(cfg, tmp_path)
    history = json.loads((tmp_path / "metrics.json").read_text())
    (events,) = (tmp_path / "tensorboard" / "train").glob("events.out.tfevents.*")
    acc = EventAccumulator(str(events.parent), size_guidance={"scalars": 0, "tensors": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    logged = {k for h in history for k in h if k != "iteration"}
    assert logged == tags  # every metric, nothing else
    for key in TRAIN_METRICS:
        want = [(h["iteration"], h[key]) for h in history if key in h]
        got = [(e.step, e.value) for e in acc.Scalars(key)]
        assert [s for s, _ in got] == [s for s, _ in want], key
        assert [v for _, v in got] == pytest.approx([v for _, v in want], rel=1e-6), key
    text = acc.Tensors("config/text_summary")[0].tensor_proto.string_val[0].decode()
    assert "num_envs: 4" in text and "backend: tensorboard" in text  # the full config
    assert asdict(cfg)["algo"]["iterations"] == 2 and "iterations: 2" in text


@pytest.mark.slow
def test_wandb_report_run_holds_heatmap_images_and_grid_table(sweep_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    report.build_report(sweep_dir, tmp_path, logger_cfg=LoggerConfig(backend="wandb"))
    (run,) = wandb_offline_runs(tmp_path)
    assert run.job_type == "report" and run.exit_code == 0
    assert run.config["settings"]["num_initial_states"] == 16
    (media,) = [r for r in run.history if "report/grid" in r]
    files = run.path / "files"
    for key in IMAGES:
        image = media[key]
        assert image["_type"] == "image-file" and image["path"] in run.files
        png = (files / image["path"]).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
    grid = media["report/grid"]
    assert grid["_type"] == "table-file" and grid["ncols"] == len(GRID_KEYS)
    table = json.loads((files / grid["path"]).read_text())
    swept = json.loads((sweep_dir / "sweep.json").read_text())["grid"]
    assert table["columns"] == list(GRID_KEYS)
    assert table["data"] == [[r[k] for k in GRID_KEYS] for r in swept]
    (scalars,) = [r for r in run.history if "report/num_pairs" in r]
    assert scalars["report/num_pairs"] == 2


@pytest.mark.slow
def test_sweep_report_logs_its_full_config(policy_file, tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    cfg = compose_eval("sweep", SMALL + [f"policy={policy_file}", "grid.omega_n=[3]",
                                         "grid.zeta=[0.4]", "report=true", "logger=wandb"])
    assert sweep_main(cfg, tmp_path) == 0
    (run,) = wandb_offline_runs(tmp_path)
    assert run.config["grid"] == {"omega_n": [3.0], "zeta": [0.4]}
    assert run.config["env"]["max_steps"] == 30 and run.config["env"]["plant"] == "quadrotor"
    assert run.config["logger"]["backend"] == "wandb" and run.config["report"] is True
    assert all(any(k in r for r in run.history) for k in IMAGES)


@pytest.mark.slow
def test_tensorboard_report_holds_heatmap_images(sweep_dir, tmp_path):
    report.build_report(sweep_dir, tmp_path, logger_cfg=LoggerConfig(backend="tensorboard"))
    acc = EventAccumulator(str(tmp_path / "tensorboard" / "report"),
                           size_guidance={"images": 0, "scalars": 0, "tensors": 0})
    acc.Reload()
    assert sorted(acc.Tags()["images"]) == IMAGES
    for key in IMAGES:
        (image,) = acc.Images(key)
        assert image.encoded_image_string[:8] == b"\x89PNG\r\n\x1a\n" and image.width > 100
    assert acc.Scalars("report/num_pairs")[0].value == 2
    grid = acc.Tensors("report/grid/text_summary")[0].tensor_proto.string_val[0].decode()
    assert grid.startswith("| omega_n | zeta |")


def test_logger_none_and_mode_disabled_write_nothing(tmp_path, monkeypatch):
    assert make_logger(LoggerConfig(backend="none"), tmp_path, "train") is None
    monkeypatch.setenv("WANDB_MODE", "disabled")
    logger = make_logger(LoggerConfig(backend="wandb"), tmp_path / "d", "train", {"a": 1})
    logger.log_metrics({"x": 1.0}, step=0)
    logger.experiment.finish()
    assert not list((tmp_path / "d").rglob("*.wandb"))
    assert os.environ["WANDB_MODE"] == "disabled"  # the logger does not change the process env


def test_reader_rejects_a_file_that_is_not_a_wandb_log(tmp_path):
    run = tmp_path / "offline-run-x"
    run.mkdir()
    (run / "run-x.wandb").write_bytes(b"not a wandb log")
    with pytest.raises(ValueError, match="not a wandb transaction log"):
        read_wandb_offline_run(run)
