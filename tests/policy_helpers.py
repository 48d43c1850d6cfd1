"""Shared helpers of the transfer/sweep/report tests: policy files and composed eval configs."""

from __future__ import annotations

from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

from cascade_rl.training.checkpoint import save_policy
from cascade_rl.training.models import make_actor

EVAL_CONF = Path(__file__).resolve().parents[1] / "conf"
BOUNDS = {"action_low": [-5.0, -0.1], "action_high": [5.0, 0.1]}
#: A small, fast problem: 16 initial conditions x 30 steps (>= 16 per pair: see docs/sweep.md,
#: "Batched vs per pair").
SMALL = ["env.max_steps=30", "eval.num_initial_states=16"]


def save_test_policy(path: str | Path, seed: int = 0, scale: float = 0.5) -> Path:
    """An untrained actor, its weights perturbed by a seeded generator, saved as a policy file.

    The same ``seed`` gives the same file (the actor's own initialisation is seeded too).
    """
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        actor = make_actor(**BOUNDS)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(scale * torch.randn(p.shape, generator=g))
    save_policy(actor, path, spec=dict(BOUNDS))
    return Path(path)


def compose_eval(name: str, overrides: list[str]) -> DictConfig:
    """``conf/<name>.yaml`` composed with ``overrides`` (no Hydra run dir)."""
    import cascade_rl.sweep  # noqa: F401  (registers the schemas)
    import cascade_rl.transfer  # noqa: F401

    with initialize_config_dir(str(EVAL_CONF), version_base=None):
        return compose(name, overrides=overrides)


def small_train_cfg(**over):
    """A tiny :class:`~cascade_rl.config.TrainConfig` (4 envs x 20 steps, 2 iterations, no logger);
    ``over`` sets dotted keys, e.g. ``small_train_cfg(**{"algo.epochs": 1})``."""
    from cascade_rl.config import TrainConfig

    cfg = TrainConfig()
    cfg.env.num_envs, cfg.env.max_steps = 4, 20
    cfg.algo.iterations, cfg.algo.epochs, cfg.algo.minibatch_size = 2, 2, 40
    cfg.eval.num_initial_states, cfg.eval.every = 4, 1
    cfg.logger.backend, cfg.progress = "none", False
    for key, value in over.items():
        obj = cfg
        *path, last = key.split(".")
        for p in path:
            obj = getattr(obj, p)
        setattr(obj, last, value)
    return cfg
