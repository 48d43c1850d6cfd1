"""The main job on the local dashboard: one TensorBoard run per ``make run``, under ``results/``.

:func:`log_main_job` writes ``<results>/dashboard/<name>/events.out.tfevents.*`` through TorchRL's
:class:`~torchrl.record.loggers.TensorboardLogger`, ``<name>`` being what the job changed
(:func:`run_name`): the training history (every scalar the trainer logged, at step = training
iteration), the sweep's report (the heatmaps as images, the grid as a Markdown table, its
summary scalars), the training summary and the config. The trainer's own wandb offline run is
left as it is. ``make dashboard`` serves it (its ``LOGDIRS`` include ``results``);
:func:`how_to_look` is the closing note of the main job's summary.

Examples:
    >>> run_name([])
    'default'
    >>> run_name(["seed=1", "actor=full_range"], ["grid.omega_n=[2,6]"])
    'actor=full_range,seed=1,sweep.grid.omega_n=[2,6]'
    >>> run_name(["checkpoint=runs/a/checkpoint.pt"])  # one dir level, whatever the values
    'checkpoint=runs_a_checkpoint.pt'
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from torchrl.record.loggers import TensorboardLogger

from cascade_rl.reporting.console import region_summary
from cascade_rl.reporting.report import log_report
from cascade_rl.tracking import finish, log_metrics, tensorboard_config

__all__ = ["DASHBOARD_DIR", "DEFAULT_LOGDIRS", "MAIN_COLUMNS", "run_name", "log_main_job",
           "how_to_look"]

#: The sub-folder of the results dir holding one TensorBoard run per main job.
DASHBOARD_DIR = "dashboard"
#: ``make dashboard``'s default ``LOGDIRS`` (relative to the repository root).
DEFAULT_LOGDIRS = ("outputs", "multirun", "results")
_UNSAFE = re.compile(r"[^A-Za-z0-9_=.,+\-\[\]~]")
_MAX_NAME = 200  # bytes; a dir name may have 255


def run_name(overrides: Sequence[str], sweep_overrides: Sequence[str] = ()) -> str:
    """The dashboard name of a main job: what differs from ``make run``.

    Hydra's ``override_dirname`` convention: the training overrides, sorted, then the sweep's
    (``--sweep``) prefixed ``sweep.``, joined by ``,``; ``"default"`` with none. Characters
    other than letters, digits and ``_=.,+-[]~`` become ``_`` (a ``/`` would open a sub-dir);
    a name over 200 characters is cut and ends with a hash of the whole.
    """
    items = sorted(overrides) + sorted(f"sweep.{o}" for o in sweep_overrides)
    if not items:
        return "default"
    name = _UNSAFE.sub("_", ",".join(items))
    if name in (".", ".."):
        return name.replace(".", "_")
    if len(name) > _MAX_NAME:
        name = name[:_MAX_NAME - 9] + "-" + hashlib.sha1(name.encode()).hexdigest()[:8]
    return name


def _as_dict(config: Any) -> Any:
    return dataclasses.asdict(config) if dataclasses.is_dataclass(config) else config


#: The columns of ``report/grid_main`` after the two gains (the full grid has 28).
MAIN_COLUMNS = ("certified", "failure_count", "certificate_episodes", "failure_upper",
                "failure_probability", "tracking_error", "bound", "bound_fit", "diverged")


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return v if isinstance(v, str) else json.dumps(v, default=str)


def _markdown(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def log_main_job(results_dir: str | os.PathLike, overrides: Sequence[str],
                 sweep_overrides: Sequence[str] = (), *, configs: Mapping[str, Any],
                 metrics: str | os.PathLike, report: Mapping[str, Any],
                 summary: Mapping[str, Any] | None = None) -> Path:
    """Writes the TensorBoard run of one main job; returns its dir.

    The run is ``results_dir/dashboard/<run_name(overrides, sweep_overrides)>/``; an earlier
    run of the same name (the same command) is replaced, as the job's other results are.

    Args:
        results_dir: the main job's results folder (``--results``).
        overrides: the Hydra overrides of the training config (the command line's).
        sweep_overrides: those of the sweep config (``--sweep``).

    Keyword Args:
        configs: the full configs by name (``{"train": TrainConfig, "sweep": SweepConfig}``,
            dataclasses or dicts): the Text tab's ``config`` (YAML, with the overrides) and the
            HParams tab's hyperparameters.
        metrics: the trainer's ``metrics.json`` (one dict per iteration): every key but
            ``iteration`` becomes a scalar at step ``iteration`` (the tags of the wandb run:
            ``train/*``, ``eval/*``, ``time/fps`` in env-steps/s, ...).
        report: what :func:`cascade_rl.reporting.report.build_report` returned: the certified
            heatmap becomes the image ``certificate/certified_region`` and the certified region
            the text ``certificate/region`` (the main picture, first in TensorBoard), the
            heatmaps the images ``report/<name>``, the grid the text ``report/grid`` (every
            column) and ``report/grid_main`` (the gains and :data:`MAIN_COLUMNS`, readable in
            the Text tab), plus the ``report/*`` scalars
            (:func:`cascade_rl.reporting.report.log_report`), all at step 0.
        summary: the training summary (iterations, frames, trained_at, last eval), logged
            with the sweep's reduced-model figures as the text ``summary``.
    """
    name = run_name(overrides, sweep_overrides)
    root = Path(results_dir) / DASHBOARD_DIR
    if (root / name).exists():
        shutil.rmtree(root / name)
    logger = TensorboardLogger(name, log_dir=str(root))
    try:
        config = {"overrides": {"train": list(overrides), "sweep": list(sweep_overrides)},
                  **{k: _as_dict(v) for k, v in configs.items()}}
        tensorboard_config(logger.experiment, config)
        for row in json.loads(Path(metrics).read_text()):
            log_metrics(logger, {k: v for k, v in row.items() if k != "iteration"},
                        step=int(row["iteration"]))
        table = report["table"]
        images = {k.removesuffix(".png"): p for k, p in report["files"].items()
                  if k.endswith(".png")}
        log_report(logger, table, images)
        if "certified_heatmap" in images:  # the main picture, in a section of its own
            import matplotlib.image as mpimg

            logger.experiment.add_image(
                "certificate/certified_region",
                mpimg.imread(str(images["certified_heatmap"]))[..., :3], global_step=0,
                dataformats="HWC")
            logger.experiment.add_text(
                "certificate/region",
                "    " + region_summary(table.settings, table.rows).replace("\n", "\n    "),
                global_step=0)
        cols = [*table.gains, *MAIN_COLUMNS]
        logger.experiment.add_text(
            "report/grid_main", _markdown(cols, [[r.get(k) for k in cols] for r in table.rows]),
            global_step=0)
        text = {**(summary or {}), **{f"reduced/{k}": v for k, v in table.reduced.items()}}
        logger.experiment.add_text("summary", _markdown(["key", "value"], list(text.items())),
                                   global_step=0)
    finally:
        finish(logger)
    return Path(logger.log_dir)


def _logdir(path: Path) -> tuple[str, str]:
    """(``make dashboard`` arguments, the run's name on the dashboard) for a run dir."""
    path = path.resolve()
    try:
        rel = path.relative_to(Path.cwd().resolve())
    except ValueError:
        rel = None
    if rel is not None and rel.parts and rel.parts[0] in DEFAULT_LOGDIRS:
        return "", rel.as_posix()
    top = path.parent.parent  # the results dir: <results>/dashboard/<name>
    shown = os.path.relpath(top) if rel is not None else str(top)
    return f" LOGDIRS={shown}", f"{top.name}/{path.relative_to(top).as_posix()}"


def _wandb_run(train_dir: Path) -> Path | None:
    """The training's wandb offline run: the newest ``wandb/offline-run-*`` whose log was last
    written after ``metrics.json`` (wandb finishes after it), so not an earlier job's run."""
    metrics = train_dir / "metrics.json"
    runs = sorted(train_dir.glob("wandb/offline-run-*"))  # the names start with the time
    if not runs or not metrics.is_file():
        return None
    logs = list(runs[-1].glob("run-*.wandb"))
    return runs[-1] if logs and logs[0].stat().st_mtime >= metrics.stat().st_mtime else None


def how_to_look(run_dir: str | os.PathLike, train_dir: str | os.PathLike,
                port: int = 6006) -> str:
    """The closing note of the main job's summary: how to see the run and upload the wandb run.

    Args:
        run_dir: the dir :func:`log_main_job` returned.
        train_dir: the training run dir (holds ``wandb/offline-run-*`` with the wandb logger;
            no upload line without one).
        port (int): ``make dashboard``'s ``PORT``.
    """
    args, shown = _logdir(Path(run_dir))
    lines = [f"  look at it: make dashboard{args}  ->  http://127.0.0.1:{port}",
             f"    TensorBoard run {shown}"]
    run = _wandb_run(Path(train_dir))
    if run is not None:
        run = run.resolve()
        try:
            run = run.relative_to(Path.cwd().resolve())
        except ValueError:
            pass
        lines += ["  upload the wandb run when a wandb server is reachable (after `wandb login`):",
                  f"    wandb sync {run}"]
    return "\n".join(lines)
