"""What the command schemas share: the seed range, the device check, the dual-ascent checks of a
multiplier, tracking (:class:`LoggerConfig`) and the fixed evaluation set (:class:`EvalConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

from cascade_rl.config.checks import check_fields, check_range, fail, setting

__all__ = ["COMPILE_HELP", "TANH_KERNELS", "MAX_SEED", "check_device", "check_dual_ascent",
           "LoggerConfig", "EvalConfig"]

#: The help of ``compile`` (every command has it).
COMPILE_HELP = ("compile the env step with `torch.compile(fullgraph=True)` (training's "
                "collection; every rollout of transfer/sweep/certify); equal to eager within "
                "float32 rounding, not bit for bit; a few seconds of compile per env shape, so it "
                "pays only for long runs (docs/performance.md)")

#: The evaluation policy's hidden-tanh kernels (``cascade_rl.policy.deterministic``): the
#: evaluation commands' ``tanh`` choices.
TANH_KERNELS = ("torch", "sigmoid")

#: Largest ``seed`` / ``eval.seed`` (torch's generators take a 64-bit seed; the envs' need >= 0).
MAX_SEED = 2**63 - 1


def check_device(device: str) -> None:
    """``cpu``, ``cuda``, ``cuda:<i>`` or ``mps``, and available on this machine."""
    kind, sep, index = str(device).partition(":")
    if kind not in ("cpu", "cuda", "mps"):
        fail("device", kind, "one of ['cpu', 'cuda', 'mps']")
    if kind == "cpu" and not sep:
        return
    import torch

    if kind == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if not count:
            why = "a CPU-only build of torch" if torch.version.cuda is None else "no GPU found"
            fail("device", device, f"'cpu' (CUDA is not available on this machine: {why})")
        if sep and not (index.isdigit() and int(index) < count):
            fail("device", device, f"'cuda' or 'cuda:<i>' with i in [0, {count - 1}]")
    elif kind == "mps":
        mps = getattr(torch.backends, "mps", None)
        if mps is None or not mps.is_available():
            fail("device", device, "'cpu' (MPS is not available on this machine)")
        if sep:
            fail("device", device, "'mps'")
    else:
        fail("device", device, "'cpu'")


def check_dual_ascent(p: str, cfg) -> None:
    """The dual-ascent steps of a multiplier: ``lambda_0``, ``lr``, ``lr_up``, ``lambda_max``."""
    check_range(f"{p}.lambda_0", cfg.lambda_0, 0, None)
    check_range(f"{p}.lr", cfg.lr, 0, None, lo_open=True)
    if cfg.lr_up is not None:
        check_range(f"{p}.lr_up", cfg.lr_up, 0, None, lo_open=True)
    if cfg.lambda_max is not None:
        check_range(f"{p}.lambda_max", cfg.lambda_max, cfg.lambda_0, None)


@dataclass
class LoggerConfig:
    """Experiment tracking. wandb runs offline unless ``mode=online`` (or ``WANDB_MODE``)."""

    backend: str = setting("wandb", "`wandb` (offline by default), `csv`, `tensorboard` or "
                           "`none`", choices=("wandb", "csv", "tensorboard", "none"))
    project: str = setting("cascade_rl", "wandb project")
    mode: str = setting("offline", "wandb mode: `offline`, `online`, `disabled` (online if this "
                        "or WANDB_MODE says so; `disabled` wins)",
                        choices=("offline", "online", "disabled"))
    group: str | None = setting(None, "wandb group (null: none)")

    def check(self, p: str) -> None:
        check_fields(self, p)


@dataclass
class EvalConfig:
    """The fixed evaluation set (docs/spec.md §6) and the "trained" criterion (docs/spec.md §4)."""

    num_initial_states: int = setting(
        100, "N, the fixed evaluation initial conditions (docs/spec.md §6)", low=1, high=1_000_000)
    seed: int = setting(2024, "seed of the N initial conditions (the same set for every gain "
                        "pair)", low=0, high=MAX_SEED)
    every: int = setting(5, "evaluate the deterministic policy every this many iterations "
                         "(train)", low=1)
    goal_distance: float = setting(
        0.25, "'trained' needs a mean final distance to the goal <= this (the plant's "
        "outer-state units; train)", low=0, lo_open=True)
    min_in_goal: float = setting(
        0.0, "'trained' also needs this fraction of the evaluation episodes to end strictly "
        "within goal_radius of the goal (0: not required; not for a plant that declares no goal "
        "entries; train)", low=0, high=1)
    goal_radius: float = setting(0.1, "the goal ball's radius for min_in_goal (the task's bonus "
                                 "radius: 0.1)", low=0, lo_open=True)

    def check(self, p: str) -> None:
        check_fields(self, p)
