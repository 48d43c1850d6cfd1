"""Shared helpers of the transfer/sweep/report tests: policy files and composed eval configs."""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import DictConfig

from cascade_rl.config.settings import CONF_DIR
from cascade_rl.policy.file import save_policy
from cascade_rl.policy.network import make_actor

EVAL_CONF = CONF_DIR
BOUNDS = {"action_low": [-5.0, -0.1], "action_high": [5.0, 0.1]}
#: A small, fast problem: 16 initial conditions x 30 steps (>= 16 per pair: see docs/sweep.md,
#: "Batched vs per pair").
SMALL = ["env.max_steps=30", "eval.num_initial_states=16"]
#: :func:`small_train_cfg`'s base: 4 envs x 20 steps, 2 iterations, no logger.
SMALL_TRAIN = ["env.num_envs=4", "env.max_steps=20", "algo.iterations=2", "algo.epochs=2",
               "algo.minibatch_size=40", "eval.num_initial_states=4", "eval.every=1",
               "logger=none", "progress=false"]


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
    from cascade_rl.config.settings import compose

    return compose(name, overrides)


def override_value(value) -> str:
    """A Python value as the right-hand side of a Hydra override (``key=<this>``)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(override_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{override_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (Path, str)):
        text = str(value)
        return f"'{text}'" if any(c in text for c in " ,=[]{}:'\"") else text
    return repr(value)


def small_train_cfg(**over):
    """Validated, tiny ``train`` settings (:data:`SMALL_TRAIN`: 4 envs x 20 steps, 2 iterations,
    no logger), composed from ``conf/train.yaml``; ``over`` sets dotted keys, e.g.
    ``small_train_cfg(**{"algo.epochs": 1})`` (each becomes the override ``key=value``)."""
    from cascade_rl.config.settings import compose_settings

    return compose_settings(
        "train", SMALL_TRAIN + [f"{k}={override_value(v)}" for k, v in over.items()])
