"""The walkthrough of docs/new_plant.md: a plant defined outside cascade_rl/ (examples/dc_motor)
runs through train, sweep and report, selected by config alone (tiny budgets)."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "new_plant.md"
TINY = {
    "cascade_rl.train": ["algo.iterations=2", "env.num_envs=4", "env.max_steps=20",
                         "eval.num_initial_states=4", "eval.every=1", "logger=none",
                         "progress=false"],
    "cascade_rl.sweep": ["eval.num_initial_states=8", "env.max_steps=20", "grid.k_p=[1.0,5.0]",
                         "grid.k_i=[5.0]"],
    "cascade_rl.report": [],
    "cascade_rl.plants.check": [],
}


def walkthrough() -> list[str]:
    """The shell lines of the doc's ```bash block (continuations joined)."""
    (block,) = re.findall(r"^```bash\n(.*?)^```$", DOC.read_text(), re.S | re.M)
    return [line.strip() for line in block.replace("\\\n", " ").splitlines() if line.strip()]


@pytest.mark.slow
def test_the_example_plant_runs_through_the_clis(tmp_path):
    env = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1"}
    ran = []
    for line in walkthrough():
        line = line.replace("outputs/dc_motor", str(tmp_path))
        if line.startswith("export "):
            key, value = line.removeprefix("export ").split("=", 1)
            env[key] = value
            continue
        argv = shlex.split(line)
        assert argv[:2] == ["python", "-m"], line
        module = argv[2]
        cmd = [sys.executable, "-m", module, *argv[3:], *TINY[module]]
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, f"{line}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
        if module == "cascade_rl.plants.check":
            assert "passes: cascade_identity 0" in proc.stdout, proc.stdout
        ran.append(module)
    assert ran == ["cascade_rl.plants.check", "cascade_rl.train", "cascade_rl.sweep",
                   "cascade_rl.report"]
    assert (tmp_path / "train" / "policy.pt").is_file()
    doc = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    assert doc["settings"]["plant"] == "dc_motor_plant.DCMotorPlant"
    assert doc["settings"]["gain_names"] == ["k_p", "k_i"]
    assert [(r["k_p"], r["k_i"]) for r in doc["grid"]] == [(1.0, 5.0), (5.0, 5.0)]
    assert all(r["alpha"] is not None and r["alpha"] < 1 for r in doc["grid"])  # a certificate
    for name in ("table.csv", "failure_heatmap.png", "tracking_error_heatmap.png",
                 "certified_heatmap.png"):
        assert (tmp_path / "sweep" / name).stat().st_size > 0, name
    assert (tmp_path / "sweep" / "table.csv").read_text().startswith("k_p,k_i,")


def test_cascade_rl_does_not_know_the_example_plant():
    """No file of the package names the example: it is selected by config alone."""
    for path in (ROOT / "cascade_rl").rglob("*.py"):
        text = path.read_text()
        assert "dc_motor" not in text and "DCMotor" not in text, path
