"""Atomic checkpoints and portable policy files."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModule

__all__ = [
    "atomic_save", "atomic_write_text", "atomic_write_json", "load_checkpoint", "save_policy",
    "load_policy", "DeterministicPolicy",
]

POLICY_FORMAT = "cascade_rl.policy/1"


def _atomic(path: Path, write) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_save(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save`` to a temporary file in the same folder, then rename: never half-written."""
    _atomic(Path(path), lambda f: torch.save(obj, f))


def atomic_write_text(text: str, path: str | os.PathLike) -> None:
    """Writes ``text`` atomically (temporary file + rename)."""
    _atomic(Path(path), lambda f: f.write(text.encode()))


def atomic_write_json(obj: Any, path: str | os.PathLike) -> None:
    """Writes ``obj`` as indented JSON atomically."""
    atomic_write_text(json.dumps(obj, indent=2, sort_keys=False) + "\n", path)


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Loads a checkpoint, raising ``FileNotFoundError``/``ValueError`` with the path on failure."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # corrupt or not a torch file
        raise ValueError(f"cannot read checkpoint {path}: {err}") from err


def save_policy(actor, path: str | os.PathLike, *, spec: dict, meta: dict | None = None) -> None:
    """Saves a policy that :func:`load_policy` rebuilds without the training config.

    Args:
        actor: the actor built by :func:`cascade_rl.models.make_actor`.
        path: destination file.

    Keyword Args:
        spec (dict): the :func:`~cascade_rl.models.make_actor` keyword arguments (bounds, sizes).
        meta (dict, optional): anything else worth keeping (training config, iteration, scores).
    """
    atomic_save(
        {"format": POLICY_FORMAT, "spec": spec, "state_dict": actor.state_dict(),
         "meta": meta or {}},
        path,
    )


def load_policy(path: str | os.PathLike, device: str | torch.device = "cpu") -> TensorDictModule:
    """Loads a saved policy as a deterministic ``TensorDictModule`` ``"observation" -> "action"``.

    The returned module maps ``[*B, 4]`` outer states to ``[*B, 2]`` actions ``[dF, theta*]``
    (the squashed mean of the trained distribution) and runs on any env built by
    :mod:`cascade_rl.envs`, reduced or closed loop.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the file is not a cascade_rl policy or is corrupt.
    """
    from cascade_rl.models import make_actor

    data = load_checkpoint(path)
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
        raise ValueError(f"{path} is not a cascade_rl policy file (format {POLICY_FORMAT})")
    actor = make_actor(**data["spec"])
    actor.load_state_dict(data["state_dict"])
    actor.eval()
    module = DeterministicPolicy(actor).to(device)
    module.meta = data.get("meta", {})
    return module


class DeterministicPolicy(TensorDictModule):
    """Wraps a probabilistic actor: writes its deterministic action and nothing else."""

    def __init__(self, actor):
        super().__init__(_ActorMean(actor), in_keys=["observation"], out_keys=["action"])


class _ActorMean(torch.nn.Module):
    def __init__(self, actor):
        super().__init__()
        self.actor = actor

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        td = TensorDict({"observation": observation}, batch_size=observation.shape[:-1])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.actor(td).get("action")
