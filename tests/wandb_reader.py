"""Reading back what an offline wandb run wrote (config, history, summary, files), with no
account and no network: the tests' view of a run's wandb log (``docs/tracking.md``)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from cascade_rl.tracking import wandb_log_records

__all__ = ["OfflineRun", "read_wandb_offline_run", "wandb_offline_runs"]


@dataclass
class OfflineRun:
    """What an offline wandb run recorded (its ``run-<id>.wandb`` log and ``files/``).

    Attributes:
        path: the ``offline-run-*`` dir.
        run_id, project, name, group, job_type: the run's identity.
        config: the run config (nested dicts; keys as logged).
        history: one dict per ``log`` call; media (``wandb.Image``, ``wandb.Table``) as
            their JSON description (``{"_type", "path", ...}``).
        summary: the final summary.
        files: paths (relative to ``files/``) of the files the run saved, media included.
        exit_code: the exit code recorded by ``finish`` (``None`` if the run did not finish).
    """

    path: Path
    run_id: str = ""
    project: str = ""
    name: str = ""
    group: str = ""
    job_type: str = ""
    config: dict = field(default_factory=dict)
    history: list[dict] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    files: list[str] = field(default_factory=list)
    exit_code: int | None = None

    def metric(self, key: str) -> list[float]:
        """The values ``key`` took in the history, in order."""
        return [row[key] for row in self.history if key in row]


def _put(target: dict, item, value) -> None:
    keys = list(item.nested_key) or [item.key]
    for k in keys[:-1]:
        target = target.setdefault(k, {})
    target[keys[-1]] = value


def _items(target: dict, items) -> dict:
    for item in items:
        _put(target, item, json.loads(item.value_json))
    return target


def read_wandb_offline_run(run_dir: str | os.PathLike) -> OfflineRun:
    """Reads an ``offline-run-*`` dir with wandb's own protobuf schema (``wandb.proto``).

    wandb 0.31 keeps an offline run's config, history and summary only in its
    ``run-<id>.wandb`` transaction log (``files/`` holds the media and saved files; ``wandb
    sync`` uploads both), and ``wandb.Api`` reads synced runs only: this decodes the log.
    """
    from wandb.proto import wandb_internal_pb2 as pb

    run_dir = Path(run_dir)
    (log,) = run_dir.glob("run-*.wandb")
    run = OfflineRun(run_dir)
    for data in wandb_log_records(log):
        record = pb.Record()
        record.ParseFromString(data)
        kind = record.WhichOneof("record_type")
        if kind == "run":
            r = record.run
            run.run_id, run.project, run.name = r.run_id, r.project, r.display_name
            run.group, run.job_type = r.run_group, r.job_type
            _items(run.config, r.config.update)
        elif kind == "config":
            _items(run.config, record.config.update)
        elif kind == "history":
            run.history.append(_items({}, record.history.item))
        elif kind == "summary":
            _items(run.summary, record.summary.update)
        elif kind == "files":
            run.files += [f.path for f in record.files.files if f.path not in run.files]
        elif kind == "exit":
            run.exit_code = record.exit.exit_code
    run.config.pop("_wandb", None)
    return run


def wandb_offline_runs(root: str | os.PathLike) -> list[OfflineRun]:
    """Every offline wandb run under ``root`` (at any depth), read, sorted by path."""
    return [read_wandb_offline_run(p) for p in sorted(Path(root).rglob("offline-run-*"))
            if p.is_dir()]
