"""``python -m cascade_rl.train``: PPO-Lagrangian on the reduced-order quadrotor (Hydra entry)."""

from __future__ import annotations

import sys
from dataclasses import asdict
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from tqdm import tqdm

from cascade_rl.checkpoint import atomic_write_json
from cascade_rl.config import ConfigError, TrainConfig, register_configs, to_settings
from cascade_rl.tracking import finish, log_metrics, log_summary, make_logger
from cascade_rl.trainer import PPOLagrangianTrainer

register_configs()


def run(cfg: TrainConfig, run_dir: str | Path) -> dict:
    """Trains (or resumes); writes ``checkpoint.pt``, ``cfg.output`` and ``metrics.json``.

    ``metrics.json`` is the per-iteration history kept in the checkpoint, so a run killed and
    resumed has one entry per iteration, without gaps or duplicates.
    """
    if cfg.safety.target_delta is not None:  # certified training (docs/certify.md)
        from cascade_rl.certified_training import run_certified

        return run_certified(cfg, run_dir)
    run_dir = Path(run_dir)
    torch.set_num_threads(cfg.threads)
    logger = make_logger(cfg.logger, run_dir, "train", asdict(cfg))
    trainer = PPOLagrangianTrainer(cfg, run_dir, logger)
    ckpt = Path(cfg.checkpoint) if cfg.checkpoint else run_dir / "checkpoint.pt"
    if cfg.resume or cfg.checkpoint:
        trainer.resume(ckpt)
        print(f"resumed from {ckpt} at iteration {trainer.iteration}")
    bar = tqdm(total=cfg.algo.iterations, initial=trainer.iteration, disable=not cfg.progress,
               dynamic_ncols=True)
    try:
        while not trainer.done():
            m = trainer.step()
            log_metrics(logger, {k: v for k, v in m.items() if k != "iteration"}, m["iteration"])
            bar.update(1)
            bar.set_postfix(fps=f"{m['time/fps']:.0f}", ret=f"{m['train/episode_return']:.1f}",
                            cost=f"{m['train/episode_cost']:.2f}",
                            lam=f"{m['train/lambda']:.3f}",
                            p_fail=f"{trainer.history[-1].get('eval/p_fail', float('nan')):.2f}")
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


@hydra.main(config_path="../conf", config_name="train", version_base=None)
def _hydra_main(cfg: DictConfig) -> None:
    try:
        settings = to_settings(cfg, TrainConfig)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    run(settings, HydraConfig.get().runtime.output_dir)


def main() -> None:
    _hydra_main()


if __name__ == "__main__":
    main()
