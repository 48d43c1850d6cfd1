"""Hydra launchers: a 4-job gain multirun of ``cascade_rl.transfer`` under ``joblib``,
``submitit_local`` and (with the ``ray`` extra) ``ray`` gives the batched sweep's numbers, and the
report finds the results whichever launcher ran the jobs; ``submitit_slurm`` turns the
partition, time and resources into ``#SBATCH`` lines."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from policy_helpers import SMALL, compose_eval, save_test_policy
from wandb_reader import wandb_offline_runs

from cascade_rl import report as report_cmd
from cascade_rl.config import LoggerConfig
from cascade_rl.reporting import report
from cascade_rl.sweep import run_from_config as sweep_main
from cascade_rl.tracking import sweep_group

ROOT = Path(__file__).resolve().parents[1]
OMEGA, ZETA = (2.0, 6.0), (0.3, 0.5)
pytestmark = pytest.mark.slow  # subprocess multiruns on each launcher
GAINS = [f"inner_loop.omega_n={','.join(map(str, OMEGA))}",
         f"inner_loop.zeta={','.join(map(str, ZETA))}"]  # 4 jobs


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory) -> Path:
    return save_test_policy(tmp_path_factory.mktemp("policy") / "policy.pt")


@pytest.fixture(scope="module")
def swept(tmp_path_factory, policy_file) -> dict:
    """The batched sweep on the same 4 pairs."""
    out = tmp_path_factory.mktemp("sweep")
    cfg = compose_eval("sweep", SMALL + [f"policy={policy_file}", f"grid.omega_n={list(OMEGA)}",
                                         f"grid.zeta={list(ZETA)}"])
    assert sweep_main(cfg, out) == 0
    return json.loads((out / "sweep.json").read_text())


def multirun(policy: Path, sweep_dir: Path, *launcher: str, python: str = sys.executable,
             extra_env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [python, "-m", "cascade_rl.transfer", "-m", f"policy={policy}", *GAINS, *SMALL,
         f"hydra.sweep.dir={sweep_dir}", *launcher],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
        env={**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true",
             **(extra_env or {})},
    )


def assert_report_equals_sweep(sweep_dir: Path, swept: dict) -> None:
    table = report.collect(sweep_dir)
    assert table.source == "multirun" and table.missing == [] and table.warnings == []
    assert [(r["omega_n"], r["zeta"]) for r in table.rows] == [
        (w, z) for w in OMEGA for z in ZETA]
    assert table.rows == swept["grid"]  # bit for bit (N = 16, no noise: docs/sweep.md)
    assert table.reduced == swept["reduced"]
    assert report_cmd.main([str(sweep_dir)]) == 0 and (sweep_dir / "table.json").is_file()


def test_joblib_multirun_equals_the_batched_sweep(policy_file, swept, tmp_path):
    """2 parallel workers; every job logs its pair to wandb, in one group named after the
    sweep."""
    out = tmp_path / "gains"
    proc = multirun(policy_file, out, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
                    "logger=wandb")
    assert proc.returncode == 0, proc.stderr
    assert "Joblib.Parallel(n_jobs=2" in proc.stderr + proc.stdout
    assert_report_equals_sweep(out, swept)
    runs = wandb_offline_runs(out)
    assert len(runs) == 4
    assert {r.group for r in runs} == {sweep_group("transfer", out)} == {"transfer-gains"}
    assert {r.job_type for r in runs} == {"transfer"}
    rows = {(r.config["inner_loop"]["omega_n"], r.config["inner_loop"]["zeta"]): r for r in runs}
    for want in swept["grid"]:
        run = rows[(want["omega_n"], want["zeta"])]
        assert run.config["hydra"]["sweep_dir"] == str(out.resolve())
        assert "joblib" in run.config["hydra"]["launcher"]
        (logged,) = [h for h in run.history if "transfer/failure_probability" in h]
        assert logged["transfer/failure_probability"] == want["failure_probability"]
        assert logged["transfer/tracking_error"] == pytest.approx(want["tracking_error"])
        assert run.summary["transfer/bound_reason"] == want["bound_reason"]
        assert "hydra/config.yaml" in run.files  # the job's own composed config
    # the report of the multirun joins its jobs' group
    report.build_report(out, tmp_path / "report", logger_cfg=LoggerConfig(backend="wandb"))
    (rep,) = wandb_offline_runs(tmp_path / "report")
    assert rep.group == "transfer-gains" and rep.job_type == "report"


def test_submitit_local_multirun_equals_the_batched_sweep(policy_file, swept, tmp_path):
    out = tmp_path / "gains"
    proc = multirun(policy_file, out, "hydra/launcher=submitit_local",
                    "hydra.launcher.timeout_min=5", "hydra.launcher.cpus_per_task=1")
    assert proc.returncode == 0, proc.stderr
    assert len(list((out / ".submitit").glob("*/*_result.pkl"))) == 4  # 4 submitit jobs
    assert_report_equals_sweep(out, swept)


def test_submitit_slurm_puts_partition_time_and_resources_in_the_sbatch_script(
        policy_file, tmp_path):
    """No SLURM here: stand-ins for ``srun``/``sbatch`` keep the script the launcher submits."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "srun").write_text("#!/bin/sh\nexit 1\n")
    (bin_dir / "sbatch").write_text('#!/bin/sh\ncp "$1" "$SBATCH_COPY"\n'
                                    'echo "sbatch: stand-in, not submitted" >&2\nexit 1\n')
    for f in bin_dir.iterdir():
        f.chmod(0o755)
    copy = tmp_path / "submitted.sh"
    proc = multirun(policy_file, tmp_path / "gains", "hydra/launcher=submitit_slurm",
                    "hydra.launcher.partition=gpu", "hydra.launcher.timeout_min=30",
                    "hydra.launcher.cpus_per_task=2", "hydra.launcher.mem_gb=4",
                    "hydra.launcher.gpus_per_node=1", "hydra.launcher.array_parallelism=2",
                    extra_env={"PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
                               "SBATCH_COPY": str(copy)})
    assert proc.returncode != 0 and "sbatch: stand-in, not submitted" in proc.stderr
    script = copy.read_text()
    for line in ("--partition=gpu", "--time=30", "--cpus-per-task=2", "--mem=4GB",
                 "--gpus-per-node=1", "--array=0-3%2", "--job-name=transfer"):
        assert f"#SBATCH {line}\n" in script, line
    assert "-m submitit.core._submit" in script


def test_ray_multirun_equals_the_batched_sweep(policy_file, swept, tmp_path):
    """A local Ray cluster (2 CPUs, no dashboard); needs ``pip install -e .[ray]``."""
    pytest.importorskip("ray", reason="the 'ray' extra is not installed")
    pytest.importorskip("hydra_plugins.hydra_ray_launcher",
                        reason="the 'ray' extra (hydra-ray-launcher) is not installed")
    out = tmp_path / "gains"
    proc = multirun(policy_file, out, "hydra/launcher=ray",
                    "+hydra.launcher.ray.init.num_cpus=2",
                    "+hydra.launcher.ray.init.include_dashboard=false")
    assert proc.returncode == 0, proc.stderr
    assert "Ray Launcher is launching 4 jobs" in proc.stderr + proc.stdout
    assert_report_equals_sweep(out, swept)
