"""Outputs are written atomically with normal permissions.

``cascade_rl.io`` writes a hidden temporary file beside the target, fsyncs it and renames it
over the target: a reader, or a run killed at any moment, sees the old file or the new one,
never a partial one; the file gets ``0o666 & ~umask`` (0644 under umask 022), not
``mkstemp``'s 0600.

The kill test runs ``python -m cascade_rl.report DIR`` and ``python -m cascade_rl.sweep ...
report=true`` under a wrapper that makes every write to an output file slow (256-byte chunks,
each flushed, 3 ms apart) and announces each output file it opens on stderr; the test SIGKILLs
the process a seeded random delay after a seeded random one of those announcements — while
that file is being written — and then checks every output file: it still exists if it existed,
its JSON parses, its CSV has every row, its PNG ends with the IEND chunk and decodes.
"""

from __future__ import annotations

import csv
import io
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from cli_helpers import ENV, run_cli, tiny_sweep_doc
from policy_helpers import save_test_policy

from cascade_rl.io import atomic_save, atomic_write, atomic_write_json, atomic_write_text

PNG_END = b"IEND\xaeB`\x82"
#: The files a sweep with report=true writes (and the report rewrites, all but sweep.json).
REPORT_FILES = ("table.csv", "table.json", "failure_heatmap.png", "tracking_error_heatmap.png",
                "certified_heatmap.png")
GRID = ["grid.omega_n=[2,6]", "grid.zeta=[0.3,0.7]"]
SMALL = ["env.max_steps=30", "eval.num_initial_states=16"]

#: Run as ``python slow_writes.py MODULE ARGS...``: ``python -m MODULE ARGS...`` whose writes to
#: output files (by name, and their hidden temp files) are slow and announced on stderr.
SLOW_WRITES = r'''
import builtins, io, os, runpy, sys, time

NAMES = {"table.csv", "table.json", "sweep.json"}


def watched(path):
    name = os.path.basename(str(path))
    return name in NAMES or name.endswith(".png") or (name.startswith(".") and
                                                        name.endswith(".tmp"))


class Slow:
    def __init__(self, f, name, fileno):
        self._f, self._name, self._fileno = f, name, fileno
        sys.stderr.write(f"OPEN {name}\n")
        sys.stderr.flush()

    def write(self, data):
        for i in range(0, len(data), 256):
            self._f.write(data[i:i + 256])
            self._f.flush()
            time.sleep(0.003)
        return len(data)

    def fileno(self):
        if not self._fileno:  # make PIL write through write(), slowly
            raise io.UnsupportedOperation("fileno")
        return self._f.fileno()

    def __getattr__(self, key):
        return getattr(self._f, key)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return self._f.__exit__(*exc)


_open, _fdopen = builtins.open, os.fdopen


def slow_open(file, mode="r", *args, **kwargs):
    f = _open(file, mode, *args, **kwargs)
    if isinstance(file, (str, os.PathLike)) and any(c in mode for c in "wax+") and watched(file):
        return Slow(f, os.path.basename(str(file)), fileno=False)
    return f


def slow_fdopen(fd, mode="r", *args, **kwargs):
    f = _fdopen(fd, mode, *args, **kwargs)
    try:
        path = os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        return f
    if any(c in mode for c in "wax+") and watched(path):
        return Slow(f, os.path.basename(path), fileno=True)
    return f


builtins.open, os.fdopen = slow_open, slow_fdopen
module, sys.argv = sys.argv[1], sys.argv[1:]
runpy.run_module(module, run_name="__main__", alter_sys=True)
'''


# ------------------------------------------------------------------------------ in process
@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_files_get_the_permissions_of_a_plain_open(tmp_path, mask):
    old = os.umask(mask)
    try:
        paths = [atomic_write_json({"a": 1}, tmp_path / "a.json"),
                 atomic_write_text("x", tmp_path / "sub" / "b.txt"),
                 atomic_save({"t": 1}, tmp_path / "c.pt")]
        with open(tmp_path / "plain", "w") as f:
            f.write("x")
    finally:
        os.umask(old)
    plain = (tmp_path / "plain").stat().st_mode & 0o777
    assert plain == 0o666 & ~mask
    for p in paths:
        assert p.stat().st_mode & 0o777 == 0o666 & ~mask, p
    if mask == 0o022:
        assert paths[0].stat().st_mode & 0o777 == 0o644


def test_a_failed_write_leaves_the_old_file_and_no_temp_file(tmp_path):
    path = atomic_write_text("old\n", tmp_path / "out.txt")

    def half_then_fail(f):
        f.write(b"new, partial")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        atomic_write(path, half_then_fail)
    assert path.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


@pytest.mark.slow
def test_the_report_writes_its_heatmaps_atomically(tmp_path, monkeypatch):
    """Every PNG of the report goes through ``cascade_rl.io.atomic_write`` (not a direct
    ``savefig(path)``)."""
    from cascade_rl.reporting import heatmaps, report

    written = []
    real = heatmaps.atomic_write
    monkeypatch.setattr(heatmaps, "atomic_write",
                        lambda path, write: written.append(Path(path).name) or real(path, write))
    doc = tiny_sweep_doc()
    (tmp_path / "sweep.json").write_text(json.dumps(doc))
    out = report.build_report(tmp_path / "sweep.json", tmp_path)
    pngs = sorted(p.name for p in out["files"].values() if p.suffix == ".png")
    assert pngs and sorted(n for n in written if n.endswith(".png")) == pngs


# ----------------------------------------------------------------------------- kill tests
def _complete(path: Path, pairs: int) -> str | None:
    """``None`` if ``path`` is a complete output file, else what is wrong."""
    data = path.read_bytes()
    if path.suffix == ".json":
        try:
            doc = json.loads(data)
        except ValueError as err:
            return f"JSON does not parse ({err}), {len(data)} bytes"
        if path.name == "sweep.json" and len(doc.get("grid", [])) != pairs:
            return "sweep.json without every pair"
        return None
    if path.suffix == ".csv":
        rows = list(csv.reader(io.StringIO(data.decode())))
        return None if data.endswith(b"\n") and len(rows) == pairs + 1 else (
            f"CSV with {len(rows)} rows, {len(data)} bytes")
    if path.suffix == ".png":
        if not data.endswith(PNG_END):
            return f"PNG without its IEND chunk ({len(data)} bytes)"
        import matplotlib.image

        try:
            matplotlib.image.imread(io.BytesIO(data), format="png")
        except Exception as err:  # a PNG that does not decode
            return f"PNG does not decode: {err}"
        return None
    return None


def _kill_runs(module: str, args: list[str], folder: Path, names: tuple[str, ...],
               kills: list[tuple[int, float]], script: Path, pairs: int) -> dict:
    """Runs ``module args`` under the slow-write wrapper once per ``(event, delay)`` in
    ``kills``, SIGKILLs it ``delay`` s after its ``event``-th announced output file, and checks
    every file of ``names`` in ``folder`` after each kill.

    Returns:
        ``{"killed_during": [file being written at each kill], "stray_tmp": [count per kill]}``
    """
    seen = {"killed_during": [], "stray_tmp": [], "problems": []}
    for event, delay in kills:
        before = {n for n in names if (folder / n).exists()}
        old = {n: (folder / n).read_bytes() for n in before}
        proc = subprocess.Popen([sys.executable, str(script), module, *args], cwd=folder.parent,
                                env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True)
        opened, deadline = [], time.monotonic() + 120
        for line in proc.stderr:
            if line.startswith("OPEN "):
                opened.append(line.split(None, 1)[1].strip())
                if len(opened) > event:
                    time.sleep(delay)
                    break
            if time.monotonic() > deadline:
                break
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
        proc.stderr.close()
        seen["killed_during"].append(opened[-1] if len(opened) > event else None)
        for n in names:
            path = folder / n
            if n in before and not path.exists():
                seen["problems"].append(f"{n} vanished (kill during {opened[-1:]})")
            elif path.exists() and path.read_bytes() != old.get(n):
                why = _complete(path, pairs)
                if why:
                    seen["problems"].append(f"{n}: {why} (kill during {opened[-1:]})")
        tmp = [p for p in folder.glob(".*.tmp")]
        seen["stray_tmp"].append(len(tmp))
        for p in tmp:  # each kill is judged on its own
            p.unlink()
    return seen


@pytest.mark.slow
def test_a_killed_report_or_sweep_leaves_old_or_new_files_never_partial(tmp_path):
    policy = save_test_policy(tmp_path / "policy.pt")
    base = tmp_path / "sweep_a"
    sweep_args = [f"policy={policy}", *SMALL, *GRID, "report=true"]
    first = run_cli("cascade_rl.sweep", [*sweep_args, f"hydra.run.dir={base}"], tmp_path)
    assert first.returncode == 0, first.explain()
    names = ("sweep.json", *REPORT_FILES)
    for n in names:
        assert _complete(base / n, 4) is None, n
    other = tmp_path / "sweep_b"
    shutil.copytree(base, other)
    script = tmp_path / "slow_writes.py"
    script.write_text(SLOW_WRITES)

    rng = random.Random(12)  # 5 kills of report (6 files), 3 of sweep (7 files)
    report_kills = [(rng.randrange(len(REPORT_FILES)), rng.uniform(0.0, 0.03)) for _ in range(5)]
    sweep_kills = [(rng.randrange(len(names)), rng.uniform(0.0, 0.03)) for _ in range(3)]
    t0 = time.monotonic()
    with ThreadPoolExecutor(2) as pool:
        rep = pool.submit(_kill_runs, "cascade_rl.report", [str(base)], base, REPORT_FILES,
                          report_kills, script, 4)
        swp = pool.submit(_kill_runs, "cascade_rl.sweep", [*sweep_args, f"hydra.run.dir={other}"],
                          other, names, sweep_kills, script, 4)
        rep, swp = rep.result(), swp.result()
    wall = time.monotonic() - t0
    print(f"kills: report during {rep['killed_during']}, sweep during {swp['killed_during']}; "
          f"stray temp files per kill: report {rep['stray_tmp']}, sweep {swp['stray_tmp']}; "
          f"{wall:.1f} s")
    assert not rep["problems"] and not swp["problems"], rep["problems"] + swp["problems"]
    # the kills did land while the outputs were being written
    assert sum(k is not None for k in rep["killed_during"] + swp["killed_during"]) >= 6
