"""Experiment tracking through TorchRL's loggers: wandb (offline by default), TensorBoard, CSV.

:func:`make_logger` builds the configured logger writing under a run dir and attaches the
run's full config; inside a Hydra job it adds the job's Hydra context (overrides, job number,
sweep dir, launcher) and, for wandb, copies of the job's ``.hydra/*.yaml`` files
(``files/hydra/``). The jobs of one multirun share a wandb group named after the sweep
(:func:`sweep_group`), whichever launcher ran them. :func:`finish` waits until wandb has
written its run's exit record (read with :func:`wandb_log_records`); ``docs/tracking.md`` has
the rest.

Examples:
    >>> wandb_mode("offline", env={})
    'offline'
    >>> wandb_mode("offline", env={"WANDB_MODE": "online"})  # either setting makes it live
    'online'
    >>> wandb_mode("online", env={"WANDB_MODE": "offline"})
    'online'
    >>> wandb_mode("online", env={"WANDB_MODE": "disabled"})  # "disabled" wins
    'disabled'
    >>> sweep_group("transfer", "multirun/transfer/2025-01-01_12-00-00")
    'transfer-2025-01-01_12-00-00'
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from torchrl.record.loggers import Logger

from cascade_rl.config import LoggerConfig
from cascade_rl.io import atomic_write_text

__all__ = [
    "make_logger", "log_metrics", "log_summary", "finish", "wandb_mode", "hydra_context",
    "truncate_csv_log", "flatten_config",
    "sweep_group", "wandb_log_records",
]

_MODE_ALIASES = {"dryrun": "offline", "run": "online"}


def wandb_mode(cfg_mode: str, env: Mapping[str, str] | None = None) -> str:
    """The wandb mode from ``logger.mode`` and the environment's ``WANDB_MODE``.

    ``"disabled"`` if either says so, else ``"online"`` if either says so, else ``"offline"``:
    offline by default, and one setting (either one) makes the run live.
    """
    env = os.environ if env is None else env
    modes = {cfg_mode, _MODE_ALIASES.get(env.get("WANDB_MODE", ""), env.get("WANDB_MODE"))}
    for mode in ("disabled", "online"):
        if mode in modes:
            return mode
    return "offline"


def sweep_group(job_name: str, sweep_dir: str | os.PathLike) -> str:
    """The wandb group of a multirun's jobs: ``<job name>-<sweep dir name>``."""
    return f"{job_name}-{Path(str(sweep_dir)).name}"


def hydra_context() -> dict | None:
    """The running Hydra job's context (``None`` outside a Hydra job).

    ``{"job_name", "mode": "run" | "multirun", "overrides", "output_dir", "launcher",
    "sweeper"}`` plus, in a multirun, ``"sweep_dir"``, ``"job_num"`` and ``"group"``
    (:func:`sweep_group`).
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode
    from omegaconf import OmegaConf

    if not HydraConfig.initialized():
        return None
    hc = HydraConfig.get()
    multirun = hc.mode == RunMode.MULTIRUN
    ctx = {
        "job_name": hc.job.name, "mode": "multirun" if multirun else "run",
        "overrides": list(OmegaConf.to_container(hc.overrides.task)),
        "output_dir": hc.runtime.output_dir,
        "launcher": OmegaConf.select(hc, "launcher._target_"),
        "sweeper": OmegaConf.select(hc, "sweeper._target_"),
    }
    if multirun:
        ctx.update(sweep_dir=str(Path(hc.sweep.dir).resolve()), job_num=int(hc.job.num),
                   group=sweep_group(hc.job.name, hc.sweep.dir))
    return ctx


def make_logger(cfg: LoggerConfig, run_dir: str | os.PathLike, exp_name: str,
                config: dict | None = None, *, name: str | None = None,
                group: str | None = None) -> Logger | None:
    """Builds the configured TorchRL logger writing under ``run_dir`` (``None`` for ``"none"``).

    Args:
        cfg (LoggerConfig): backend, wandb project/mode/group.
        run_dir: the run (job) dir; wandb writes ``run_dir/wandb/offline-run-*``, TensorBoard
            ``run_dir/tensorboard/<exp_name>/``, CSV ``run_dir/csv/<exp_name>/``.
        exp_name (str): ``"train"``, ``"transfer"`` or ``"report"`` (wandb's job type, the
            TensorBoard/CSV sub-dir).
        config (dict, optional): the run's full config, attached to the run (plus, in a Hydra
            job, ``"hydra"``: :func:`hydra_context`).

    Keyword Args:
        name (str, optional): wandb display name (default ``exp_name``, ``exp_name_<job num>``
            in a multirun).
        group (str, optional): wandb group when ``cfg.group`` is unset; default the
            multirun's :func:`sweep_group` (none for a single run).

    wandb runs offline unless ``cfg.mode == "online"`` or ``WANDB_MODE=online`` (see
    :func:`wandb_mode`); offline needs no account and no network.
    """
    if cfg.backend == "none":
        return None
    run_dir = Path(run_dir)
    ctx = hydra_context()
    config = dict(config or {})
    if ctx is not None:
        config["hydra"] = ctx
    if cfg.backend == "csv":
        from torchrl.record.loggers import CSVLogger

        logger = CSVLogger(exp_name, log_dir=str(run_dir / "csv"))
        if config:
            logger.log_hparams(config)
        return logger
    if cfg.backend == "tensorboard":
        from torchrl.record.loggers import TensorboardLogger

        logger = TensorboardLogger(exp_name, log_dir=str(run_dir / "tensorboard"))
        if config:
            tensorboard_config(logger.experiment, config)
        return logger
    from torchrl.record.loggers import WandbLogger

    mode = wandb_mode(cfg.mode)
    group = cfg.group or group or (ctx or {}).get("group")
    if name is None:
        name = f"{exp_name}_{ctx['job_num']}" if ctx and "job_num" in ctx else exp_name
    kwargs = {"group": group} if group else {}
    previous = os.environ.get("WANDB_MODE")
    try:
        logger = WandbLogger(exp_name, offline=mode != "online", save_dir=str(run_dir),
                             project=cfg.project, config=config, mode=mode, name=name,
                             job_type=exp_name, log_env_packages=False, **kwargs)
    finally:  # TorchRL sets WANDB_MODE=dryrun for the whole process when offline
        if previous is None:
            os.environ.pop("WANDB_MODE", None)
        else:
            os.environ["WANDB_MODE"] = previous
    if mode != "disabled" and (run_dir / ".hydra").is_dir():
        _save_hydra_files(logger.experiment, run_dir / ".hydra")
    return logger


def _save_hydra_files(run, hydra_dir: Path) -> None:
    """Copies the job's ``.hydra/*.yaml`` into the run's ``files/hydra/`` (copies, not
    wandb's symlinks, so a moved or copied run dir still syncs) and records them."""
    import shutil

    dst = Path(run.dir) / "hydra"
    dst.mkdir(parents=True, exist_ok=True)
    for f in sorted(hydra_dir.glob("*.yaml")):
        shutil.copyfile(f, dst / f.name)
    run.save(str(dst / "*.yaml"), base_path=run.dir, policy="now")


def flatten_config(d: Mapping, prefix: str = "") -> dict[str, Any]:
    """Nested mappings -> one level with dotted keys, the values as they are.

    Examples:
        >>> flatten_config({"seed": 0, "algo": {"lr": 0.1, "hidden": [64]}})
        {'seed': 0, 'algo.lr': 0.1, 'algo.hidden': [64]}
    """
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(flatten_config(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _flatten(d: Mapping) -> dict[str, Any]:
    """:func:`flatten_config` with values a TensorBoard hparam takes (``"null"``, JSON)."""
    return {k: "null" if v is None else v if isinstance(v, (bool, int, float, str))
            else json.dumps(v) for k, v in flatten_config(d).items()}


def tensorboard_config(writer, config: dict) -> None:
    """The config as a YAML text (``config``) and as hparams, in the run's own event file."""
    from omegaconf import OmegaConf
    from torch.utils.tensorboard.summary import hparams

    text = OmegaConf.to_yaml(OmegaConf.create(json.loads(json.dumps(config, default=str))))
    writer.add_text("config", "```yaml\n" + text + "```", global_step=0)
    for summary in hparams(_flatten(config), {}):  # add_hparams would open another run dir
        writer.file_writer.add_summary(summary)


def truncate_csv_log(run_dir: str | os.PathLike, exp_name: str, from_step: int) -> None:
    """Drops the rows with ``step >= from_step`` of a CSV logger's scalar files under
    ``run_dir/csv/<exp_name>/scalars/`` (a resumed run logs those steps again)."""
    folder = Path(run_dir) / "csv" / exp_name / "scalars"
    for path in sorted(folder.glob("*.csv")) if folder.is_dir() else []:
        lines = path.read_text().splitlines(keepends=True)
        keep = [ln for ln in lines if not ln.split(",", 1)[0].strip().lstrip("-").isdigit()
                or int(ln.split(",", 1)[0]) < from_step]
        if len(keep) != len(lines):
            atomic_write_text("".join(keep), path)


def log_metrics(logger: Logger | None, metrics: dict, step: int) -> None:
    """Logs every scalar in ``metrics`` at ``step`` (one wandb history row)."""
    if logger is None:
        return
    logger.log_metrics({name: float(value) for name, value in metrics.items()}, step=step)


def log_summary(logger: Logger | None, values: dict) -> None:
    """Puts ``values`` (any JSON value: strings, bools, ``None``) in the wandb run summary;
    TensorBoard/CSV get them as one text entry ``summary``."""
    if logger is None:
        return
    from torchrl.record.loggers import WandbLogger

    if isinstance(logger, WandbLogger):
        logger.experiment.summary.update(values)
    elif hasattr(logger.experiment, "add_text"):
        text = "\n".join(f"{k}: {json.dumps(v)}" for k, v in values.items())
        logger.experiment.add_text("summary", text, global_step=0)


def finish(logger: Logger | None, timeout: float = 30.0) -> None:
    """Closes the run: finishes wandb, flushes and closes TensorBoard.

    wandb's ``finish`` returns before its service has written the offline log: this waits (up
    to ``timeout`` seconds) until the log holds the run's exit record, so the run dir is
    complete (ready for ``wandb sync``) on return.
    """
    exp = getattr(logger, "experiment", None)
    if exp is None:
        return
    if hasattr(exp, "finish"):
        settings = getattr(exp, "settings", None)
        offline = getattr(settings, "mode", None) in ("offline", "dryrun")
        log = Path(settings.sync_file) if offline and settings.sync_file else None
        exp.finish()
        if log is not None:
            _wait_for_exit_record(log, timeout)
    elif hasattr(exp, "close"):
        exp.close()


def _wait_for_exit_record(log: Path, timeout: float) -> bool:
    import time
    import warnings

    from wandb.proto import wandb_internal_pb2 as pb

    deadline = time.monotonic() + timeout
    while True:
        try:
            for data in wandb_log_records(log):
                record = pb.Record()
                record.ParseFromString(data)
                if record.WhichOneof("record_type") == "exit":
                    return True
        except (OSError, ValueError):  # not there yet, or a chunk half written
            pass
        if time.monotonic() > deadline:
            warnings.warn(f"wandb has not finished writing {log} after {timeout:g} s",
                          stacklevel=3)
            return False
        time.sleep(0.05)


_BLOCK, _HEADER = 32768, 7  # LevelDB log format, as wandb writes it
_FULL, _FIRST, _MIDDLE, _LAST = 1, 2, 3, 4


def wandb_log_records(path: Path) -> Iterator[bytes]:
    """The records of a ``.wandb`` file (header ``:W&B`` + magic 0xBEE1 + version 0, then
    32 KiB blocks of ``crc32 (u32) | length (u16) | type (u8) | data`` chunks); checksums are
    verified."""
    buf = Path(path).read_bytes()
    if buf[:4] != b":W&B" or struct.unpack("<HB", buf[4:7]) != (0xBEE1, 0):
        raise ValueError(f"{path} is not a wandb transaction log")
    pos, pending = 7, b""
    while pos + _HEADER <= len(buf):
        left = _BLOCK - pos % _BLOCK
        if left < _HEADER:  # block trailer
            pos += left
            continue
        crc, length, kind = struct.unpack("<IHB", buf[pos:pos + _HEADER])
        if crc == length == kind == 0:  # zero padding to the end of the block
            pos += left
            continue
        data = buf[pos + _HEADER:pos + _HEADER + length]
        if zlib.crc32(data, zlib.crc32(bytes([kind]))) & 0xFFFFFFFF != crc:
            raise ValueError(f"{path}: bad checksum at byte {pos}")
        pos += _HEADER + length
        if kind == _FULL:
            yield data
        elif kind == _FIRST:
            pending = data
        elif kind == _MIDDLE:
            pending += data
        elif kind == _LAST:
            yield pending + data
            pending = b""
