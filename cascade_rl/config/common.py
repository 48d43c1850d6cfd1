"""What the command schemas share: the seed range, the device check, the dual-ascent checks of a
multiplier, tracking (:class:`LoggerConfig`) and the fixed evaluation set (:class:`EvalConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

from cascade_rl.config.checks import check_choice, check_range
from cascade_rl.config.checks import fail as _fail

__all__ = ["MAX_SEED", "check_device", "check_dual_ascent", "LoggerConfig", "EvalConfig"]

_range, _choice = check_range, check_choice

#: Largest ``seed`` / ``eval.seed`` (torch's generators take a 64-bit seed; the envs' need >= 0).
MAX_SEED = 2**63 - 1


def check_device(device: str) -> None:
    """``cpu``, ``cuda``, ``cuda:<i>`` or ``mps``, and available on this machine."""
    kind, sep, index = str(device).partition(":")
    _choice("device", kind, ("cpu", "cuda", "mps"))
    if kind == "cpu" and not sep:
        return
    import torch

    if kind == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if not count:
            why = "a CPU-only build of torch" if torch.version.cuda is None else "no GPU found"
            _fail("device", device, f"'cpu' (CUDA is not available on this machine: {why})")
        if sep and not (index.isdigit() and int(index) < count):
            _fail("device", device, f"'cuda' or 'cuda:<i>' with i in [0, {count - 1}]")
    elif kind == "mps":
        mps = getattr(torch.backends, "mps", None)
        if mps is None or not mps.is_available():
            _fail("device", device, "'cpu' (MPS is not available on this machine)")
        if sep:
            _fail("device", device, "'mps'")
    else:
        _fail("device", device, "'cpu'")


def check_dual_ascent(p: str, cfg) -> None:
    """The dual-ascent steps of a multiplier: ``lambda_0``, ``lr``, ``lr_up``, ``lambda_max``."""
    _range(f"{p}.lambda_0", cfg.lambda_0, 0, None)
    _range(f"{p}.lr", cfg.lr, 0, None, lo_open=True)
    if cfg.lr_up is not None:
        _range(f"{p}.lr_up", cfg.lr_up, 0, None, lo_open=True)
    if cfg.lambda_max is not None:
        _range(f"{p}.lambda_max", cfg.lambda_max, cfg.lambda_0, None)


@dataclass
class LoggerConfig:
    """Experiment tracking. wandb runs offline unless ``mode=online`` (or ``WANDB_MODE``)."""

    backend: str = "wandb"
    project: str = "cascade_rl"
    mode: str = "offline"
    group: str | None = None

    def check(self, p: str) -> None:
        _choice(f"{p}.backend", self.backend, ("wandb", "csv", "tensorboard", "none"))
        _choice(f"{p}.mode", self.mode, ("offline", "online", "disabled"))


@dataclass
class EvalConfig:
    """The fixed evaluation set (docs/spec.md §6) and the "trained" criterion (docs/spec.md §4)."""

    num_initial_states: int = 100
    seed: int = 2024
    every: int = 5
    goal_distance: float = 0.25
    #: "trained" also needs this fraction of the evaluation episodes to end strictly within
    #: ``goal_radius`` of the goal (0: no such requirement)
    min_in_goal: float = 0.0
    goal_radius: float = 0.1

    def check(self, p: str) -> None:
        _range(f"{p}.num_initial_states", self.num_initial_states, 1, 1_000_000)
        _range(f"{p}.seed", self.seed, 0, MAX_SEED)
        _range(f"{p}.every", self.every, 1, None)
        _range(f"{p}.goal_distance", self.goal_distance, 0, None, lo_open=True)
        _range(f"{p}.min_in_goal", self.min_in_goal, 0, 1)
        _range(f"{p}.goal_radius", self.goal_radius, 0, None, lo_open=True)
