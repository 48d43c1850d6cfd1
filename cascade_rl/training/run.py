"""One training run: train (or resume), checkpoint, write the policy and the metrics history."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import torch

from cascade_rl.config import TrainConfig
from cascade_rl.config.checks import ConfigError
from cascade_rl.io import atomic_write_json
from cascade_rl.tracking import finish, log_metrics, log_summary, make_logger, truncate_csv_log
from cascade_rl.training.checkpoint import load_resume_state
from cascade_rl.training.progress import Progress
from cascade_rl.training.run_lock import RunLock
from cascade_rl.training.trainer import PPOLagrangianTrainer, check_resume_config
from cascade_rl.validation import check_memory, machine_memory

__all__ = ["run", "start", "check_inputs", "train_memory_bytes"]


def train_memory_bytes(cfg: TrainConfig) -> dict[str, int]:
    """A generous estimate of what training ``cfg`` needs, in bytes: ``"rollout"`` (one
    iteration's ``num_envs x max_steps`` frames and the evaluation's
    ``eval.num_initial_states x max_steps``, at the sweep's
    :data:`~cascade_rl.config.memory.BYTES_PER_ENV_STEP`) and ``"networks"`` (actor,
    critic and cost critic of ``actor.hidden``: weights, gradients and two Adam moments, plus a
    minibatch's activations).

    Examples:
        >>> from cascade_rl.config.settings import compose_settings
        >>> m = train_memory_bytes(compose_settings("train"))
        >>> m["rollout"] < 2**30 and m["networks"] < 2**30
        True
    """
    from cascade_rl.config.memory import BYTES_PER_ENV_STEP
    from cascade_rl.plants import get_plant

    e, hidden = cfg.env, [int(h) for h in cfg.actor.hidden]
    sizes = [get_plant(e.plant).physics.outer_dim, *hidden, 4]
    params = sum((a + 1) * b for a, b in zip(sizes, sizes[1:]))
    networks = 3 * 4 * 4 * params + 3 * 4 * 3 * cfg.algo.minibatch_size * sum(hidden)
    rollout = (e.num_envs + cfg.eval.num_initial_states) * e.max_steps * BYTES_PER_ENV_STEP
    return {"rollout": rollout, "networks": networks}


def check_inputs(cfg: TrainConfig, run_dir: str | Path | None) -> None:
    """What training reads, checked without writing anything: the memory estimate
    (:func:`train_memory_bytes`) against this machine's memory and, with ``resume`` or
    ``checkpoint``, the checkpoint (``run_dir/checkpoint.pt`` by default: skipped when
    ``run_dir`` is ``None``): plain data, whole, finite, of this run's config.

    Raises:
        ConfigError, FileNotFoundError, ValueError: naming the key or the file.
    """
    need = train_memory_bytes(cfg)
    key = ("actor.hidden", list(cfg.actor.hidden)) if need["networks"] > need["rollout"] else (
        "env.num_envs", cfg.env.num_envs)
    try:
        check_memory(sum(need.values()), machine_memory(), "training with "
                     f"env.num_envs={cfg.env.num_envs}, env.max_steps={cfg.env.max_steps}, "
                     f"actor.hidden={list(cfg.actor.hidden)}", "lower env.num_envs, "
                     "env.max_steps, eval.num_initial_states or actor.hidden",
                     per=" (this machine's memory)")
    except ValueError as err:
        raise ConfigError(f"invalid config value {key[0]}={key[1]!r}: {err}") from None
    if cfg.resume or cfg.checkpoint:
        if cfg.checkpoint:
            ckpt = Path(cfg.checkpoint)
        elif run_dir is not None:
            ckpt = Path(run_dir) / "checkpoint.pt"
        else:
            return
        check_resume_config(load_resume_state(ckpt), cfg, ckpt,
                            allow_changes=cfg.resume_allow_changes)


def start(cfg: TrainConfig, run_dir: str | Path) -> PPOLagrangianTrainer:
    """Builds the trainer and, with ``resume``/``checkpoint``, loads the checkpoint: everything
    that reads inputs, before any training (a bad input raises here, naming it).

    Raises:
        ConfigError, FileNotFoundError, ValueError: a bad config value or checkpoint file.
    """
    run_dir = Path(run_dir)
    check_inputs(cfg, run_dir)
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
    trainer.run_lock = lock  # held until run() ends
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
        trainer = trainer if trainer is not None else start(cfg, run_dir)
        try:
            return _run(cfg, run_dir, trainer)
        finally:
            if getattr(trainer, "run_lock", None) is not None:  # start()'s hold
                trainer.run_lock.release()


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
