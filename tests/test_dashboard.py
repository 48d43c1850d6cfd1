"""``make dashboard``: TensorBoard on a loopback port over the runs' event files."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from torchrl.record.loggers import TensorboardLogger

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str) -> str | None:
    try:
        with urllib.request.urlopen(url, timeout=2) as response:
            return response.read().decode()
    except (urllib.error.URLError, ConnectionError, TimeoutError):
        return None


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_dashboard_serves_the_runs_on_loopback(tmp_path):
    runs = tmp_path / "outputs"
    logger = TensorboardLogger("train", log_dir=str(runs / "train" / "run1" / "tensorboard"))
    logger.log_scalar("train/lambda", 1.0, step=0)
    logger.experiment.close()
    port = _free_port()
    venv = Path(sys.prefix)
    # -o: this venv is already installed (do not let make reinstall it from a newer pyproject)
    proc = subprocess.Popen(
        ["make", "-s", "-o", str(venv / ".installed"), "dashboard", f"VENV={venv}",
         f"PORT={port}", f"LOGDIRS={runs}"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True,  # its own process group: make and tensorboard stop together
    )
    try:
        deadline, listing = time.monotonic() + 60, None
        while time.monotonic() < deadline and proc.poll() is None:
            listing = _get(f"http://127.0.0.1:{port}/data/runs")
            if listing and json.loads(listing):
                break
            time.sleep(0.25)
        assert proc.poll() is None, proc.stdout.read()
        assert json.loads(listing) == ["outputs/train/run1/tensorboard/train"]
        assert "scalars" in json.loads(_get(f"http://127.0.0.1:{port}/data/plugins_listing"))
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        proc.stdout.close()
    assert _get(f"http://127.0.0.1:{port}/data/runs") is None  # stopped
