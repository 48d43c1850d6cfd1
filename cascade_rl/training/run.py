"""One training run: train (or resume), checkpoint, write the policy and the metrics history."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import torch

from cascade_rl.config.schema import TrainConfig
from cascade_rl.io import atomic_write_json
from cascade_rl.tracking import finish, log_metrics, log_summary, make_logger, truncate_csv_log
from cascade_rl.training.progress import Progress
from cascade_rl.training.run_lock import RunLock
from cascade_rl.training.trainer import PPOLagrangianTrainer

__all__ = ["run", "start"]


def start(cfg: TrainConfig, run_dir: str | Path) -> PPOLagrangianTrainer:
    """Builds the trainer and, with ``resume``/``checkpoint``, loads the checkpoint: everything
    that reads inputs, before any training (a bad input raises here, naming it).

    Raises:
        ConfigError, FileNotFoundError, ValueError: a bad config value or checkpoint file.
    """
    run_dir = Path(run_dir)
    torch.set_num_threads(cfg.threads)
    lock = RunLock(run_dir)
    lock.acquire()  # refuse a run dir another live run owns, before any work
    try:
        trainer = PPOLagrangianTrainer(cfg, run_dir)
        ckpt = Path(cfg.checkpoint) if cfg.checkpoint else run_dir / "checkpoint.pt"
        if cfg.resume or cfg.checkpoint:
            trainer.resume(ckpt, allow_changes=cfg.resume_allow_changes)
            print(f"resumed from {ckpt} at iteration {trainer.iteration}")
    except BaseException:  # a refused input leaves the run dir free
        lock.release()
        raise
    return trainer


def run(cfg: TrainConfig, run_dir: str | Path,
        trainer: PPOLagrangianTrainer | None = None) -> dict:
    """Trains (or resumes); writes ``checkpoint.pt``, ``cfg.output`` and ``metrics.json``.

    ``metrics.json`` is the per-iteration history kept in the checkpoint, so a run killed and
    resumed has one entry per iteration, without gaps or duplicates. ``trainer``: from
    :func:`start` (built here when ``None``). With ``safety.target_delta`` set this is
    certified training (:func:`cascade_rl.training.certified.run_certified`).
    """
    if cfg.safety.target_delta is not None:  # certified training (docs/certify.md)
        from cascade_rl.training.certified import run_certified

        return run_certified(cfg, run_dir)
    run_dir = Path(run_dir)
    with RunLock(run_dir):
        return _run(cfg, run_dir, trainer if trainer is not None else start(cfg, run_dir))


def _run(cfg: TrainConfig, run_dir: Path, trainer: PPOLagrangianTrainer) -> dict:
    if trainer.iteration:  # a resumed run logs each iteration once
        truncate_csv_log(run_dir, "train", trainer.iteration)
    logger = trainer.logger = make_logger(cfg.logger, run_dir, "train", asdict(cfg))
    bar = Progress(cfg.algo.iterations, trainer.iteration, enabled=cfg.progress)
    try:
        while not trainer.done():
            m = trainer.step()
            log_metrics(logger, {k: v for k, v in m.items() if k != "iteration"}, m["iteration"])
            bar.update(trainer.iteration, {
                "fps": f"{m['time/fps']:.0f}", "ret": f"{m['train/episode_return']:.1f}",
                "cost": f"{m['train/episode_cost']:.2f}", "lam": f"{m['train/lambda']:.3f}",
                "p_fail": f"{trainer.history[-1].get('eval/p_fail', float('nan')):.2f}"})
            if trainer.iteration % cfg.checkpoint_every == 0:
                trainer.save_checkpoint()
        trainer.save_checkpoint()
        trainer.save_policy(run_dir / cfg.output)
        atomic_write_json(trainer.history, run_dir / "metrics.json")
        log_summary(logger, {"iterations": trainer.iteration, "frames": trainer.frames,
                             "trained_at": trainer.trained_at})
    finally:
        bar.close()
        trainer.shutdown()
        finish(logger)
    last_eval = next((h for h in reversed(trainer.history) if "eval/p_fail" in h), {})
    summary = {"iterations": trainer.iteration, "frames": trainer.frames,
               "trained_at": trainer.trained_at, "policy": str(run_dir / cfg.output),
               **{k: v for k, v in last_eval.items() if k.startswith("eval/")}}
    print("train summary:", summary)
    return summary
