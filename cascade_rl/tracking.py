"""Experiment tracking through TorchRL's loggers (wandb offline by default, CSV, TensorBoard)."""

from __future__ import annotations

import os
from pathlib import Path

from torchrl.record.loggers import Logger

from cascade_rl.config import LoggerConfig

__all__ = ["make_logger", "log_metrics", "finish"]


def make_logger(cfg: LoggerConfig, run_dir: str | os.PathLike, exp_name: str,
                config: dict | None = None) -> Logger | None:
    """Builds the configured TorchRL logger writing under ``run_dir`` (``None`` for ``"none"``).

    wandb runs offline unless ``cfg.mode == "online"``; the environment's ``WANDB_MODE`` wins
    when set. The full config is attached to the run.
    """
    run_dir = Path(run_dir)
    if cfg.backend == "none":
        return None
    if cfg.backend == "csv":
        from torchrl.record.loggers import CSVLogger

        logger = CSVLogger(exp_name, log_dir=str(run_dir / "csv"))
    elif cfg.backend == "tensorboard":
        from torchrl.record.loggers import TensorboardLogger

        logger = TensorboardLogger(exp_name, log_dir=str(run_dir / "tensorboard"))
    else:
        from torchrl.record.loggers import WandbLogger

        mode = os.environ.get("WANDB_MODE", cfg.mode)
        kwargs = {"group": cfg.group} if cfg.group else {}
        logger = WandbLogger(exp_name, offline=mode != "online", save_dir=str(run_dir),
                             project=cfg.project, config=config or {}, mode=mode,
                             log_env_packages=False, **kwargs)
        return logger
    if config:
        logger.log_hparams(config)
    return logger


def log_metrics(logger: Logger | None, metrics: dict, step: int) -> None:
    """Logs every scalar in ``metrics`` at ``step``."""
    if logger is None:
        return
    for name, value in metrics.items():
        logger.log_scalar(name, float(value), step=step)


def finish(logger: Logger | None) -> None:
    """Closes the run (flushes wandb's offline files)."""
    exp = getattr(logger, "experiment", None)
    if exp is not None and hasattr(exp, "finish"):
        exp.finish()
