"""``python -m cascade_rl.sweep``: the whole gain grid as one batch of envs (Hydra entry).

Runs every ``(omega_n, zeta)`` of the grid (default: the paper's 11 × 9) × the N evaluation
initial conditions as one ``[G, N]`` batch through :func:`cascade_rl.gain_grid.evaluate_gain_grid`
(the code path of ``cascade_rl.transfer``) and writes ``sweep.json`` atomically::

    {"settings": {...},                      # policy, N, seed, delta, noise_std, horizon, grid...
     "reduced": {"failure_probability", "return", "final_distance", "delta", "meets_delta"},
     "grid": [{omega_n, zeta, failure_probability, tracking_error, e0, D, alpha, beta,
               alpha_fit, beta_fit, L, bound, bound_vacuous, bound_reason, diverged, ...}]}

(keys of a grid row: :data:`cascade_rl.gain_grid.GRID_KEYS`; ``docs/sweep.md`` has the schema).

Examples (shell)::

    python -m cascade_rl.sweep policy=results/policy.pt
    python -m cascade_rl.sweep policy=results/policy.pt omega_n=[2,6] zeta=[0.2,0.5] report=true
    python -m cascade_rl.sweep env=motor_cart policy=cart.pt k_p=[0,1] k_i=[2,8] report=true

Another plant sweeps its own gains (``env=motor_cart``: ``k_p`` × ``k_i``, the lists of the
same names; rows keyed by them, :func:`cascade_rl.gain_grid.grid_keys`).
"""

from __future__ import annotations

import itertools
import sys
import time
from dataclasses import asdict
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from cascade_rl.checkpoint import atomic_write_json
from cascade_rl.config import SweepConfig, register_configs
from cascade_rl.envs.registry import get_plant
from cascade_rl.evaluation import evaluation_initial_states
from cascade_rl.gain_grid import (
    evaluate_gain_grid,
    load_eval_policy,
    run_policy_job,
    run_settings,
    split_reduced,
)

__all__ = ["run", "run_from_config", "reduced_block", "main"]

register_configs()


def reduced_block(reduced: dict, delta: float) -> dict:
    """``sweep.json``'s ``"reduced"``: the reduced-model figures without the ``reduced_`` prefix,
    the configured ``delta`` and whether the reduced-order policy meets it."""
    out = {k.removeprefix("reduced_"): v for k, v in reduced.items()}
    out["delta"] = float(delta)
    p = out.get("failure_probability")
    out["meets_delta"] = p is not None and p <= delta
    return out


def run(cfg: SweepConfig, run_dir: str | Path, policy=None) -> dict:
    """Evaluates the grid and writes ``cfg.output`` (relative to ``run_dir``, or absolute).

    Args:
        cfg (SweepConfig): validated settings.
        run_dir (str or Path): the Hydra run dir.
        policy: an already loaded policy; loaded from ``cfg.policy`` when ``None``.

    Returns:
        The written document ``{"settings", "reduced", "grid"}``.
    """
    from cascade_rl.report import format_grid

    torch.set_num_threads(cfg.threads)
    policy = policy if policy is not None else load_eval_policy(cfg.policy, cfg.device)
    plant = get_plant(cfg.env.name)
    if cfg.env.cost_margin:
        print(f"note: env.cost_margin={cfg.env.cost_margin} ignored: the sweep evaluates the "
              f"true cost {plant.cost_text}")
    axes = plant.grid(cfg)
    pairs = list(itertools.product(*axes))
    ics = evaluation_initial_states(cfg.eval.num_initial_states, cfg.eval.seed, plant=plant.name)
    t0 = time.perf_counter()
    results = evaluate_gain_grid(
        policy, [w for w, _ in pairs], [z for _, z in pairs], ics, env=cfg.env,
        inner_loop=cfg.inner_loop, delta=cfg.delta, lyapunov_margin=cfg.lyapunov_margin,
        seed=cfg.eval.seed, device=cfg.device,
    )
    wall = time.perf_counter() - t0
    rows, reduced = split_reduced(results)
    settings = run_settings(
        cfg.policy, env=cfg.env, inner_loop=cfg.inner_loop,
        num_initial_states=cfg.eval.num_initial_states, seed=cfg.eval.seed, delta=cfg.delta,
        lyapunov_margin=cfg.lyapunov_margin, device=cfg.device, threads=cfg.threads,
    )
    settings.update({plant.gain_names[0]: [float(w) for w in axes[0]],
                     plant.gain_names[1]: [float(z) for z in axes[1]], "num_pairs": len(pairs),
                     "wall_time_s": round(wall, 4)})
    doc = {"settings": settings, "reduced": reduced_block(reduced, cfg.delta), "grid": rows}
    path = Path(run_dir) / cfg.output
    atomic_write_json(doc, path)
    print(f"sweep: {len(pairs)} pairs x {cfg.eval.num_initial_states} initial conditions x "
          f"{cfg.env.max_steps} steps in {wall:.2f} s; reduced model failure probability "
          f"{doc['reduced']['failure_probability']:.3f}")
    print(format_grid(rows, "failure_probability", "failure probability"))
    print(f"wrote {path}")
    if cfg.report:
        from cascade_rl.report import build_report

        build_report(path, path.parent, logger_cfg=cfg.logger, config=asdict(cfg))
    elif cfg.logger.backend != "none":
        print(f"note: logger.backend={cfg.logger.backend} logs the grid and the heatmaps only "
              "with report=true")
    return doc


def run_from_config(cfg: DictConfig, run_dir: str | Path) -> int:
    """Validates ``cfg``, loads the policy and runs; returns the exit code (2 on a bad input)."""
    return run_policy_job(cfg, SweepConfig, run, run_dir)


@hydra.main(config_path="../conf", config_name="sweep", version_base=None)
def _hydra_main(cfg: DictConfig) -> None:
    code = run_from_config(cfg, HydraConfig.get().runtime.output_dir)
    if code:
        sys.exit(code)


def main() -> None:
    _hydra_main()


if __name__ == "__main__":
    main()
