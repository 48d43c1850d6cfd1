"""Per-seed table of a training configuration: does it do the task, and does it transfer?

For each seed: ``python -m cascade_rl.train`` with the configuration's overrides (in a worker
process, one torch thread, the wall time of the training measured), then the trained policy is
judged on ``--n`` initial conditions drawn from the paper's distribution with a seed no training
run uses (``--eval-seed``, default 99991; training evaluates on seed 2024):

- on the reduced model: failure probability, the fraction of episodes that end inside the goal
  ball (final distance < 0.1 m), mean final distance, mean reference variation ``D``;
- on the paper's gain grid (11 ``omega_n`` x 9 ``zeta``), no noise, the same ``--n`` initial
  conditions at every pair: failing pairs outside and inside the paper's region
  (``omega_n <= 5 and zeta <= 0.6``), the worst pair outside it, whether the transfer target of
  docs/transfer.md holds (0 failures at every pair with ``omega_n >= 6``, <= 0.005 at the other
  pairs outside the region) and the Spearman rank correlation of failure with tracking error.

Every seed run is reported; the table is printed as Markdown and written with the raw figures to
``--out`` (JSON). Configurations are named in ``CONFIGS`` (the training overrides of each).

Usage::

    python benchmarks/seed_table.py --config default --seeds 0 1 2 3 4 5 --jobs 2
    python benchmarks/seed_table.py --config paper --seeds 0 1 2
    python benchmarks/seed_table.py --name mine --overrides env.cost_margin=0.07 --seeds 0
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import shutil
import signal
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# name -> training overrides (the default config is the empty list)
CONFIGS: dict[str, list[str]] = {
    "default": [],
    # the paper's values only (docs/training.md), stopped at its first "trained" iterate
    "paper": ["algo=paper", "lagrangian=dual_ascent", "env=quadrotor_paper", "actor=full_range",
              "curriculum=none", "shaping=none", "eval=mean_distance", "algo.early_stop=true",
              "algo.iterations=800"],
    # the default before the look-ahead cost, the goal pull, the braking bound and the in-goal
    # criterion (docs/transfer.md)
    "previous_default": ["actor=gentle", "shaping=none", "eval=mean_distance"],
}
IN_BALL = 0.1  # m: the goal bonus radius


def _spearman(x: list[float], y: list[float]) -> float | None:
    """Spearman's rank correlation (average ranks for ties); None when a side is constant."""
    def ranks(v):
        order = sorted(range(len(v)), key=v.__getitem__)
        r = [0.0] * len(v)
        i = 0
        while i < len(v):
            j = i
            while j + 1 < len(v) and v[order[j + 1]] == v[order[i]]:
                j += 1
            for k in range(i, j + 1):
                r[order[k]] = (i + j) / 2.0
            i = j + 1
        return r

    rx, ry = ranks(x), ranks(y)
    mx, my = sum(rx) / len(rx), sum(ry) / len(ry)
    sxy = sum((a - mx) * (b - my) for a, b in zip(rx, ry))
    sxx = sum((a - mx) ** 2 for a in rx)
    syy = sum((b - my) ** 2 for b in ry)
    return None if sxx == 0 or syy == 0 else sxy / math.sqrt(sxx * syy)


def judge(policy_path: str, *, n: int, eval_seed: int) -> dict:
    """The reduced-model and gain-grid figures of one trained policy (see the module doc)."""
    from cascade_rl.config.settings import compose_settings
    from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
    from cascade_rl.evaluation.jobs import grid_pairs
    from cascade_rl.evaluation.rollout import (
        episode_figures,
        evaluation_initial_states,
        rollout_records,
    )
    from cascade_rl.plants import get_plant
    from cascade_rl.policy.file import load_eval_policy

    sweep = compose_settings("sweep", [f"policy={policy_path}"])
    env = sweep.env
    plant = get_plant(env.plant)
    policy = load_eval_policy(policy_path, env=env)
    ics = evaluation_initial_states(plant, n, eval_seed)
    red = plant.make_reduced_env(env, n, cost_margin=0.0, seed=eval_seed)
    fig = episode_figures(rollout_records(red, policy, ics, plant=plant), plant)
    out = {
        "reduced_failure": fig["failed"].float().mean().item(),
        "in_ball": (fig["final_distance"] < IN_BALL).float().mean().item(),
        "final_distance": fig["final_distance"].mean().item(),
        "D": fig["reference_variation"].mean().item(),
    }
    gains = grid_pairs(sweep.grid)
    t0 = time.perf_counter()
    rows = evaluate_gain_grid(policy, gains, ics, env=env, inner_loop=sweep.inner_loop,
                              seed=eval_seed)
    out["grid_seconds"] = time.perf_counter() - t0
    inside = [r for r in rows if r["omega_n"] <= 5 and r["zeta"] <= 0.6 + 1e-9]
    outside = [r for r in rows if not (r["omega_n"] <= 5 and r["zeta"] <= 0.6 + 1e-9)]
    p = "failure_probability"
    worst = max(outside, key=lambda r: r[p])
    out.update({
        "pairs_failing_outside": sum(r[p] > 0 for r in outside),
        "pairs_failing_inside": sum(r[p] > 0 for r in inside),
        "worst_outside": {"omega_n": worst["omega_n"], "zeta": worst["zeta"], p: worst[p]},
        "max_failure_omega_ge_6": max(r[p] for r in rows if r["omega_n"] >= 6),
        "max_failure_other_outside": max(
            [r[p] for r in outside if r["omega_n"] < 6] or [0.0]),
        "mean_failure_inside": sum(r[p] for r in inside) / len(inside),
        "closed_loop_D": sum(r["D"] for r in rows) / len(rows),
        "rank_corr_failure_tracking": _spearman([r[p] for r in rows],
                                                [r["tracking_error"] for r in rows]),
        "certified_pairs": sum(bool(r["certified"]) for r in rows),
        "grid": [{k: r[k] for k in ("omega_n", "zeta", p, "tracking_error", "D")}
                 for r in rows],
    })
    out["transfer_holds"] = (out["max_failure_omega_ge_6"] == 0.0
                             and out["max_failure_other_outside"] <= 0.005)
    out["task_done"] = out["reduced_failure"] <= 0.025 and out["in_ball"] >= 0.9
    return out


def die_with_parent() -> None:
    """Pool initializer: the worker is sent SIGTERM when the process that started it dies, even
    by SIGKILL (Linux ``prctl(PR_SET_PDEATHSIG)``; elsewhere a no-op), so a killed table leaves
    no training running."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG
        if os.getppid() == 1:  # the parent died before the call
            os._exit(1)


def run_seed(args: tuple) -> dict:
    """Trains one seed (timed) and judges it; runs in a worker process."""
    name, overrides, seed, n, eval_seed, workdir, rejudge = args
    os.environ.setdefault("WANDB_MODE", "offline")
    import torch

    torch.set_num_threads(1)
    from cascade_rl.config.settings import compose_settings
    from cascade_rl.io import atomic_write_json
    from cascade_rl.training import run as training

    run_dir = Path(workdir) / f"seed{seed}"
    cfg = compose_settings("train", [*overrides, f"seed={seed}", "logger=none",
                                     "progress=false"])
    trained = run_dir / "trained.json"
    if rejudge and trained.is_file():  # judge the kept policy again (e.g. with another --n)
        row = json.loads(trained.read_text())
    else:
        shutil.rmtree(run_dir, ignore_errors=True)  # a fresh run each time (the script owns it)
        t0 = time.perf_counter()
        summary = training.run(cfg, run_dir)
        seconds = time.perf_counter() - t0
        row = {"config": name, "seed": seed, "train_seconds": seconds,
               "iterations": summary["iterations"], "frames": summary["frames"],
               "trained_at": summary["trained_at"], "policy": summary["policy"]}
        atomic_write_json(row, trained)
    row.update(judge(row["policy"], n=n, eval_seed=eval_seed))
    return row


def markdown(rows: list[dict]) -> str:
    head = ("| config | seed | time to trained (s) | trained at | reduced failure | in ball | "
            "final distance (m) | D (rad) | pairs failing outside / inside | worst pair outside"
            " | transfer holds |")
    lines = [head, "|" + " --- |" * 11]
    for r in rows:
        w = r["worst_outside"]
        lines.append(
            f"| {r['config']} | {r['seed']} | {r['train_seconds']:.0f} | {r['trained_at']} | "
            f"{r['reduced_failure']:.3f} | {100 * r['in_ball']:.1f} % | "
            f"{r['final_distance']:.3f} | {r['D']:.3f} | {r['pairs_failing_outside']} / "
            f"{r['pairs_failing_inside']} | ({w['omega_n']:g}, {w['zeta']:g}): "
            f"{w['failure_probability']:.3f} | {'yes' if r['transfer_holds'] else 'no'} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="default", choices=sorted(CONFIGS))
    ap.add_argument("--name", help="name of a configuration given by --overrides")
    ap.add_argument("--overrides", nargs="*", default=None, help="training overrides")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    ap.add_argument("--n", type=int, default=1000, help="initial conditions per judgement")
    ap.add_argument("--eval-seed", type=int, default=99991)
    ap.add_argument("--jobs", type=int, default=2, help="seeds trained at once (processes)")
    ap.add_argument("--out", type=Path, default=None, help="JSON output (default results/"
                                                          "seed_table/<name>.json)")
    ap.add_argument("--runs", type=Path, default=None,
                    help="where the seeds' run dirs go (default: beside --out, <name>/)")
    ap.add_argument("--rejudge", action="store_true",
                    help="judge the policies a previous run of this name kept (no training)")
    args = ap.parse_args(argv)
    name = args.name or args.config
    overrides = args.overrides if args.overrides is not None else CONFIGS[args.config]
    out = args.out or ROOT / "results" / "seed_table" / f"{name}.json"
    work = args.runs or out.parent / name  # one training run dir per seed, kept
    jobs = [(name, overrides, s, args.n, args.eval_seed, str(work), args.rejudge)
            for s in args.seeds]
    # SIGTERM ends the pool's with-block, which terminates the workers (SIGKILL: die_with_parent)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    if args.jobs > 1:
        with mp.get_context("spawn").Pool(args.jobs, initializer=die_with_parent) as pool:
            rows = pool.map(run_seed, jobs, chunksize=1)
    else:
        rows = [run_seed(j) for j in jobs]
    from cascade_rl.io import atomic_write_json

    atomic_write_json({"config": name, "overrides": overrides, "n": args.n,
                       "eval_seed": args.eval_seed, "rows": rows}, out)
    print(f"overrides: {' '.join(overrides) or '(none)'}; N = {args.n}, eval seed "
          f"{args.eval_seed}; {args.jobs} seeds at once")
    print(markdown(rows))
    done = sum(r["task_done"] for r in rows)
    holds = sum(r["transfer_holds"] for r in rows)
    print(f"task done (reduced failure <= 0.025, >= 90 % in ball): {done}/{len(rows)}; "
          f"transfer holds: {holds}/{len(rows)}; written {out}")


if __name__ == "__main__":
    main()
