"""``make dashboard``: TensorBoard on a loopback port over the runs' event files."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
import urllib.error
import urllib.parse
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


def _poll(fetch, timeout: float = 60.0):
    """``fetch()`` until it returns something truthy (or ``timeout`` s); returns the last value."""
    deadline, value = time.monotonic() + timeout, None
    while time.monotonic() < deadline:
        value = fetch()
        if value:
            break
        time.sleep(0.25)
    return value


@contextlib.contextmanager
def _make_dashboard(logdirs: Path):
    """``make dashboard`` on a free loopback port over ``logdirs``; yields ``(url, proc)`` once
    the server answers, and stops it (and checks it is gone) on exit."""
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    venv = Path(sys.prefix)
    # -o: this venv is already installed (do not let make reinstall it from a newer pyproject)
    proc = subprocess.Popen(
        ["make", "-s", "-o", str(venv / ".installed"), "dashboard", f"VENV={venv}",
         f"PORT={port}", f"LOGDIRS={logdirs}"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True,  # its own process group: make and tensorboard stop together
    )
    try:
        _poll(lambda: proc.poll() is not None or _get(f"{url}/data/runs") is not None)
        assert proc.poll() is None, proc.stdout.read()
        yield url, proc
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        proc.stdout.close()
    assert _get(f"{url}/data/runs") is None  # stopped


def _json(url: str, path: str, **query):
    text = _get(f"{url}{path}" + (f"?{urllib.parse.urlencode(query)}" if query else ""))
    return None if text is None else json.loads(text)


needs_make = pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")


@pytest.mark.slow
@needs_make
def test_make_dashboard_serves_the_runs_on_loopback(tmp_path):
    runs = tmp_path / "outputs"
    logger = TensorboardLogger("train", log_dir=str(runs / "train" / "run1" / "tensorboard"))
    logger.log_scalar("train/lambda", 1.0, step=0)
    logger.experiment.close()
    with _make_dashboard(runs) as (url, proc):
        listing = _poll(lambda: _json(url, "/data/runs"))
        assert listing == ["outputs/train/run1/tensorboard/train"]
        assert "scalars" in _json(url, "/data/plugins_listing")


#: A tiny main job: 2 iterations of 4 envs x 20 steps, a 2 x 2 gain grid x 16 ICs x 30 steps.
TINY = ["algo.iterations=2", "env.num_envs=4", "env.max_steps=20", "eval.num_initial_states=4"]
TINY_SWEEP = ["--sweep", "grid.omega_n=[2,6]", "--sweep", "grid.zeta=[0.3,0.7]",
              "--sweep", "eval.num_initial_states=16", "--sweep", "env.max_steps=30"]
HEATMAPS = {"report/failure_heatmap", "report/tracking_error_heatmap",
            "report/certified_heatmap", "certificate/certified_region"}


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])  # IHDR width, height


@pytest.mark.slow
@needs_make
def test_main_job_on_the_dashboard(tmp_path, capsys):
    """Two tiny ``make run`` s (seeds 0, 1): ``make dashboard`` shows two runs named by their
    overrides, with the training scalars, the sweep's heatmaps, the grid and the config."""
    from cascade_rl.main import main

    results = tmp_path / "results"
    for seed in (0, 1):
        out = main(["--results", str(results), *TINY_SWEEP, *TINY, f"seed={seed}"])
    tail = capsys.readouterr().out.rstrip().splitlines()[-5:]  # the closing note
    assert tail[-1] == "=" * 78
    assert f"make dashboard LOGDIRS={results}  ->  http://127.0.0.1:6006" in tail[0]
    (wandb_run,) = [line.split("wandb sync ")[1] for line in tail if "wandb sync " in line]
    assert Path(wandb_run).is_dir() and Path(wandb_run).name.startswith("offline-run-")

    sweep = "sweep.env.max_steps=30,sweep.eval.num_initial_states=16," \
            "sweep.grid.omega_n=[2,6],"  \
            "sweep.grid.zeta=[0.3,0.7]"
    names = {seed: "results/dashboard/algo.iterations=2,env.max_steps=20,env.num_envs=4,"
                   f"eval.num_initial_states=4,seed={seed},{sweep}" for seed in (0, 1)}
    assert out["dashboard"] == results.parent / names[1]
    history = json.loads((results / "train" / "metrics.json").read_text())  # seed 1's
    logged = {k for row in history for k in row} - {"iteration"}
    assert {"train/episode_return", "train/lambda", "time/fps", "eval/p_fail"} <= logged

    with _make_dashboard(results) as (url, proc):
        def loaded():  # the summary text is the last event each run writes
            text = _json(url, "/data/plugin/text/tags") or {}
            return len(text) == 2 and all("summary/text_summary" in t for t in text.values())

        assert _poll(loaded), _json(url, "/data/runs")
        assert _json(url, "/data/runs") == sorted(names.values())
        scalars = _json(url, "/data/plugin/scalars/tags")
        images = _json(url, "/data/plugin/images/tags")
        texts = _json(url, "/data/plugin/text/tags")
        for run in names.values():
            assert logged <= set(scalars[run])
            assert set(images[run]) == HEATMAPS
            assert {"config/text_summary", "report/grid/text_summary",
                    "report/grid_main/text_summary"} <= set(texts[run])

        run = names[1]
        lam = _json(url, "/data/plugin/scalars/scalars", run=run, tag="train/lambda")
        assert [step for _, step, _ in lam] == [0, 1]
        assert [v for *_, v in lam] == pytest.approx([h["train/lambda"] for h in history])
        fails = [[s, v] for _, s, v in _json(url, "/data/plugin/scalars/scalars", run=run,
                                              tag="eval/p_fail")]
        assert fails == [[h["iteration"], pytest.approx(h["eval/p_fail"])]
                         for h in history if "eval/p_fail" in h]
        returns = [[v for *_, v in _json(url, "/data/plugin/scalars/scalars", run=r,
                                         tag="train/episode_return")] for r in names.values()]
        assert returns[0] != returns[1]  # two runs, not one run twice

        for tag in HEATMAPS:
            (image,) = _json(url, "/data/plugin/images/images", run=run, tag=tag, sample=0)
            with urllib.request.urlopen(f"{url}/data/plugin/images/individualImage?"
                                        f"{image['query']}", timeout=5) as response:
                png = response.read()
            name = {"certificate/certified_region": "certified_heatmap"}.get(
                tag, tag.removeprefix("report/")) + ".png"
            assert _png_size(png) == _png_size((results / name).read_bytes())

        (grid,) = _json(url, "/data/plugin/text/text", run=run, tag="report/grid/text_summary")
        assert "<th>omega_n</th>" in grid["text"] and grid["text"].count("<tr>") >= 1 + 4
        (grid,) = _json(url, "/data/plugin/text/text", run=run, tag="report/grid_main/text_summary")
        assert "<th>failure_probability</th>" in grid["text"]
        assert grid["text"].count("<tr>") >= 1 + 4 and "<th>e0</th>" not in grid["text"]
        (config,) = _json(url, "/data/plugin/text/text", run=run, tag="config/text_summary")
        assert "seed: 1" in config["text"] and "num_initial_states: 16" in config["text"]
