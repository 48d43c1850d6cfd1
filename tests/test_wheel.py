"""A wheel installed into a fresh venv runs every console script from an empty folder outside
the repository: the configs ship inside the wheel (``cascade_rl/conf``, mapped from the
top-level ``conf/`` by ``setup.py``), and nothing reads the checkout.

The wheel is built offline (``pip wheel --no-deps --no-build-isolation``) from a copy of the
sources; the venv (``--without-pip``, the wheel installed by this interpreter's pip with
``--python``) reaches the pinned dependencies already installed through a ``.pth`` line naming
this interpreter's site-packages (a plain path: the editable install's hooks there do not run).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from policy_helpers import SMALL, SMALL_TRAIN

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ["cascade-train", "cascade-transfer", "cascade-sweep", "cascade-certify",
           "cascade-ladder", "cascade-report", "cascade-run", "cascade-config-reference"]
GRID = ["grid.omega_n=[2,6]", "grid.zeta=[0.5]"]
pytestmark = pytest.mark.slow  # a wheel build, a venv and a subprocess per command


def _run(args: list, cwd: Path, env: dict, timeout: float = 600) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, (f"{' '.join(map(str, args))} -> {proc.returncode}\n"
                                  f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


def _build_artefacts() -> set[str]:
    """The checkout's build leftovers (an editable install's ``*.egg-info`` may already be
    there: ``make venv`` makes it)."""
    return {p.name for p in (*ROOT.glob("*.egg-info"), ROOT / "build", ROOT / "dist")
            if p.exists()}


#: What the checkout held before any wheel was built: the build must add nothing to it.
BEFORE = _build_artefacts()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    junk = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("cascade_rl", "conf"):
        shutil.copytree(ROOT / name, src / name, ignore=junk)
    out = tmp_path_factory.mktemp("wheels")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
          "--no-index", "-q", "-w", out, src], cwd=src, env=dict(os.environ))
    (whl,) = out.glob("cascade_rl-*.whl")
    return whl


def test_the_wheel_holds_every_module_and_config(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    modules = {p.relative_to(ROOT).as_posix() for p in (ROOT / "cascade_rl").rglob("*.py")}
    configs = {"cascade_rl/conf/" + p.relative_to(ROOT / "conf").as_posix()
               for p in (ROOT / "conf").rglob("*.yaml")}
    assert modules <= names and configs <= names, sorted((modules | configs) - names)
    assert "cascade_rl/conf/experiment/paper.yaml" in configs
    entry = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry).decode()
    assert all(f"{s} = " in text for s in SCRIPTS), text


def test_an_installed_wheel_runs_every_command_from_an_empty_folder(wheel, tmp_path):
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=tmp_path, env=dict(os.environ))
    py = venv / "bin" / "python"
    purelib = _run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                   cwd=tmp_path, env=dict(os.environ)).stdout.strip()
    (Path(purelib) / "pinned_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--no-index",
          "-q", wheel], cwd=tmp_path, env=dict(os.environ))

    work = tmp_path / "empty"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(WANDB_MODE="offline", WANDB_SILENT="true", OMP_NUM_THREADS="1",
               PYTHONNOUSERSITE="1", PYTHONWARNINGS="ignore")
    where = _run([py, "-c", "import cascade_rl.config.settings as s; print(s.__file__); "
                  "print(s.CONF_DIR)"], cwd=work, env=env).stdout.split()
    assert all(Path(w).is_relative_to(venv) for w in where), where  # not the checkout

    def script(name: str, *args) -> subprocess.CompletedProcess:
        return _run([venv / "bin" / name, *args], cwd=work, env=env)

    script("cascade-train", *SMALL_TRAIN, "hydra.run.dir=train")
    policy = work / "train" / "policy.pt"
    assert policy.is_file()
    with ThreadPoolExecutor(4) as pool:
        jobs = [
            pool.submit(script, "cascade-sweep", f"policy={policy}", *SMALL, *GRID,
                        "hydra.run.dir=sweep"),
            pool.submit(script, "cascade-transfer", f"policy={policy}", *SMALL,
                        "inner_loop.omega_n=6", "hydra.run.dir=transfer"),
            pool.submit(script, "cascade-certify", f"policy={policy}", "env.max_steps=20",
                        "eval.num_initial_states=16", "env.noise_std=2.0", "target_delta=0.9",
                        "hydra.run.dir=certify"),
            pool.submit(script, "cascade-run", "--results", "results", *SMALL_TRAIN,
                        *(f"--sweep={o}" for o in [*SMALL, *GRID])),
            pool.submit(script, "cascade-ladder", f"policy={policy}", *SMALL, *GRID,
                        "levels=[{name:none},{name:lag,actuator_lag:0.04}]",
                        "hydra.run.dir=ladder"),
            pool.submit(script, "cascade-config-reference"),
        ]
        reference = [j.result() for j in jobs][-1].stdout
    assert (work / "sweep" / "sweep.json").is_file()
    assert (work / "transfer" / "transfer.json").is_file()
    assert (work / "certify" / "certify.json").is_file()
    assert (work / "ladder" / "ladder.json").is_file()
    assert (work / "results" / "table.json").is_file()
    assert "`train`" in reference and "quadrotor" in reference
    script("cascade-report", "sweep")
    assert (work / "sweep" / "table.csv").is_file()
    assert _build_artefacts() == BEFORE  # built from a copy: nothing left in the checkout
