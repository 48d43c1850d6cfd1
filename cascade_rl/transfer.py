"""``python -m cascade_rl.transfer``: one inner-loop gain pair, zero-shot, with its bound (Hydra).

Runs a trained policy unchanged on the closed-loop full-order quadrotor at
``inner_loop.omega_n``/``inner_loop.zeta`` from the N evaluation initial conditions, and on the
reduced model, through :func:`cascade_rl.gain_grid.evaluate_gain_grid` (the batched sweep's code
path with one pair), then writes ``transfer.json`` (``{"settings": ..., "result": {...}}``, the
result keyed as :data:`cascade_rl.gain_grid.PAIR_KEYS`) atomically in the Hydra run dir.

Examples (shell)::

    python -m cascade_rl.transfer policy=results/policy.pt inner_loop.omega_n=6 inner_loop.zeta=0.5
    python -m cascade_rl.transfer -m policy=results/policy.pt inner_loop.omega_n=2,6 \\
        inner_loop.zeta=0.2,0.5      # one job (and one transfer.json) per pair
    python -m cascade_rl.transfer env=motor_cart policy=cart.pt inner_loop.k_p=1 inner_loop.k_i=8

Another plant (``env=motor_cart``) is evaluated at its own gains (``inner_loop.k_p``,
``inner_loop.k_i``), which are also the keys of its result.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from cascade_rl.checkpoint import atomic_write_json
from cascade_rl.config import TransferConfig, register_configs
from cascade_rl.envs.registry import get_plant
from cascade_rl.evaluation import evaluation_initial_states
from cascade_rl.gain_grid import evaluate_gain_grid, load_eval_policy, run_policy_job, run_settings
from cascade_rl.tracking import finish, log_metrics, log_summary, make_logger

__all__ = ["run", "run_from_config", "format_pair", "main"]

register_configs()


def gains_dirname(plant: str, inner_loop) -> str:
    """``omega_n=6.0_zeta=0.5`` (``k_p=1.0_k_i=8.0`` for the motor cart): the multirun job-dir
    name of ``conf/transfer.yaml``, as the resolver ``${cascade_gains:${env.name},${inner_loop}}``.

    Examples:
        >>> gains_dirname("motor_cart", {"k_p": 1.0, "k_i": 8.0})
        'k_p=1.0_k_i=8.0'
    """
    return "_".join(f"{k}={inner_loop[k]}" for k in get_plant(plant).gain_names)


OmegaConf.register_new_resolver("cascade_gains", gains_dirname, replace=True)


def _gains_text(pair: dict, plant: str = "quadrotor") -> str:
    """``omega_n=6 zeta=0.5`` (the plant's gain names and values)."""
    return " ".join(f"{k}={pair[k]:g}" for k in get_plant(plant).gain_names)


def format_pair(pair: dict, plant: str = "quadrotor") -> str:
    """A two-line human summary of one per-pair dict of :func:`evaluate_gain_grid`."""

    def bound(key: str) -> str:
        if pair[f"{key}_vacuous"]:
            return f"vacuous ({pair[f'{key}_reason']})"
        return f"{pair[key]:.4f}"

    head = f"{_gains_text(pair, plant)}: "
    if pair["diverged"]:
        return head + "DIVERGED (non-finite closed loop), counted as failure probability 1.0"
    u = get_plant(plant).tracking_unit
    return (
        head + f"failure probability {pair['failure_probability']:.3f} (reduced model "
        f"{pair['reduced_failure_probability']:.3f}), tracking error "
        f"{pair['tracking_error']:.3e} {u}, e0 {pair['e0']:.3e} {u}, D {pair['D']:.3e} {u}\n"
        f"  P(safe) >= bound: analytic {bound('bound')}; fitted {bound('bound_fit')}"
    )


def _note_ignored(env_cost_margin: float, cost_text: str = "1{p_x > 9}") -> None:
    if env_cost_margin:
        print(f"note: env.cost_margin={env_cost_margin} ignored: the transfer evaluates the true "
              f"cost {cost_text}")


def run(cfg: TransferConfig, run_dir: str | Path, policy=None) -> dict:
    """Evaluates the pair and writes ``cfg.output`` (relative to ``run_dir``) atomically.

    Args:
        cfg (TransferConfig): validated settings.
        run_dir (str or Path): the Hydra run (job) dir.
        policy: an already loaded policy; loaded from ``cfg.policy`` when ``None``.

    Returns:
        The written document ``{"settings": ..., "result": ...}``.
    """
    torch.set_num_threads(cfg.threads)
    policy = policy if policy is not None else load_eval_policy(cfg.policy, cfg.device)
    plant = get_plant(cfg.env.name)
    _note_ignored(cfg.env.cost_margin, plant.cost_text)
    ics = evaluation_initial_states(cfg.eval.num_initial_states, cfg.eval.seed, plant=plant.name)
    t0 = time.perf_counter()
    gain_1, gain_2 = plant.gains(cfg.inner_loop)
    (pair,) = evaluate_gain_grid(
        policy, [gain_1], [gain_2], ics, env=cfg.env,
        inner_loop=cfg.inner_loop, delta=cfg.delta, lyapunov_margin=cfg.lyapunov_margin,
        seed=cfg.eval.seed, device=cfg.device,
    )
    settings = run_settings(
        cfg.policy, env=cfg.env, inner_loop=cfg.inner_loop,
        num_initial_states=cfg.eval.num_initial_states, seed=cfg.eval.seed, delta=cfg.delta,
        lyapunov_margin=cfg.lyapunov_margin, device=cfg.device, threads=cfg.threads,
    )
    settings["wall_time_s"] = round(time.perf_counter() - t0, 4)
    doc = {"settings": settings, "result": pair}
    path = Path(run_dir) / cfg.output
    atomic_write_json(doc, path)
    logger = make_logger(cfg.logger, run_dir, "transfer", {**asdict(cfg), "settings": settings},
                         name=f"transfer {_gains_text(pair, plant.name)}")
    numbers = {f"transfer/{k}": float(v) for k, v in pair.items() if isinstance(v, (int, float))}
    log_metrics(logger, numbers, step=0)
    log_summary(logger, {f"transfer/{k}": v for k, v in pair.items()
                         if f"transfer/{k}" not in numbers})  # strings and nulls
    finish(logger)
    print("transfer", format_pair(pair, plant.name))
    print(f"wrote {path}")
    return doc


def run_from_config(cfg: DictConfig, run_dir: str | Path) -> int:
    """Validates ``cfg``, loads the policy and runs; returns the exit code (2 on a bad input).

    A bad config value, or a missing or corrupt policy file, prints ``error: ...`` naming it
    and writes nothing.
    """
    return run_policy_job(cfg, TransferConfig, run, run_dir)


class JobFailed(RuntimeError):
    """A multirun job with a bad input: Hydra runs the other jobs, then exits non-zero."""


@hydra.main(config_path="../conf", config_name="transfer", version_base=None)
def _hydra_main(cfg: DictConfig) -> None:
    code = run_from_config(cfg, HydraConfig.get().runtime.output_dir)
    if code and HydraConfig.get().mode == RunMode.MULTIRUN:
        raise JobFailed(f"transfer job failed (exit code {code}): see the error above")
    if code:
        sys.exit(code)


def main() -> None:
    _hydra_main()


if __name__ == "__main__":
    main()
