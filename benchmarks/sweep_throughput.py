"""Wall time of the batched gain sweep vs running the same grid pair by pair.

The paper's grid (11 omega_n × 9 zeta = 99 pairs) × N = 100 initial conditions × T = 200 steps:

- ``batched``: :func:`cascade_rl.evaluation.gain_grid.evaluate_gain_grid` on all 99 pairs (one
  ``[99, 100]`` batch of closed-loop envs + the reduced model once), first call in the process
  (``cold``), again (``warm``) and with 2 torch threads (``threads=2`` of the sweep command);
  ``jobs.sweep`` adds the JSON (what ``python -m cascade_rl.sweep`` does after start-up);
- ``sequential, in process``: ``cascade_rl.evaluation.jobs.transfer`` (one multirun job:
  load the policy, closed loop + reduced model for one pair, write ``transfer.json``) for each
  of the 99 pairs in a loop, in this process;
- ``Hydra multirun`` (estimate): real ``python -m cascade_rl.transfer -m ...`` runs of 1 and 3
  jobs give the start-up and per-job times, so a 99-job multirun (Hydra's basic launcher runs
  jobs one after another in one process) takes ``startup + 99 × per_job``;
- ``process per job`` (estimate): 99 × the mean of ``--subprocess-jobs`` single-job runs (what a
  launcher that starts one process per job pays).

Usage::

    python benchmarks/sweep_throughput.py                       # everything, ~2 minutes
    python benchmarks/sweep_throughput.py --no-sequential --subprocess-jobs 0   # batched only
    python benchmarks/sweep_throughput.py --policy results/policy.pt --profile
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import itertools
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from cascade_rl.config.settings import compose_settings
from cascade_rl.evaluation import jobs
from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
from cascade_rl.evaluation.rollout import evaluation_initial_states
from cascade_rl.plants import get_plant
from cascade_rl.policy.file import load_eval_policy, save_policy
from cascade_rl.policy.network import make_actor

ROOT = Path(__file__).resolve().parents[1]
OMEGA_N = [float(w) for w in range(2, 13)]
ZETA = [round(0.1 * z, 1) for z in range(2, 11)]


def make_policy_file(path: Path) -> Path:
    """An untrained actor with seeded, perturbed weights (timing does not depend on training)."""
    bounds = {"action_low": [-5.0, -0.1], "action_high": [5.0, 0.1]}
    torch.manual_seed(0)
    actor = make_actor(**bounds)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    save_policy(actor, path, spec=bounds)
    return path


def timed(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def hydra_transfer(policy: Path, pairs: list[tuple[float, float]], out: Path, n: int,
                   steps: int) -> float:
    """Wall time of one ``python -m cascade_rl.transfer`` process (``-m`` if several pairs)."""
    ws = ",".join(f"{w:g}" for w in dict.fromkeys(w for w, _ in pairs))
    zs = ",".join(f"{z:g}" for z in dict.fromkeys(z for _, z in pairs))
    multi = len(pairs) > 1
    cmd = [sys.executable, "-m", "cascade_rl.transfer", *(["-m"] if multi else []),
           f"policy={policy}", f"inner_loop.omega_n={ws}", f"inner_loop.zeta={zs}",
           f"env.max_steps={steps}", f"eval.num_initial_states={n}",
           f"hydra.{'sweep' if multi else 'run'}.dir={out}"]
    env = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1"}
    t, proc = timed(lambda: subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                                           env=env))
    if proc.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return t


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", type=Path, help="policy file (default: an untrained one)")
    parser.add_argument("--n", type=int, default=100, help="initial conditions per pair")
    parser.add_argument("--steps", type=int, default=200, help="horizon T")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    parser.add_argument("--no-sequential", action="store_true",
                        help="skip the in-process per-pair loop (~1 minute)")
    parser.add_argument("--subprocess-jobs", type=int, default=3,
                        help="single-job transfer processes to time (0: skip the Hydra runs)")
    parser.add_argument("--profile", action="store_true", help="cProfile the batched sweep")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    tmp = Path(tempfile.mkdtemp(prefix="sweep_bench_"))
    policy_path = args.policy or make_policy_file(tmp / "policy.pt")
    pairs = list(itertools.product(OMEGA_N, ZETA))
    common = [f"policy={policy_path}", f"env.max_steps={args.steps}",
              f"eval.num_initial_states={args.n}"]
    scfg = compose_settings("sweep", common)
    env, inner = scfg.env, scfg.inner_loop
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, {len(pairs)} pairs x "
          f"{args.n} initial conditions x {args.steps} steps, policy {policy_path}")
    res: dict[str, float] = {}

    policy = load_eval_policy(policy_path)
    ics = evaluation_initial_states(get_plant("quadrotor"), args.n)
    gains = {"omega_n": [w for w, _ in pairs], "zeta": [z for _, z in pairs]}

    def batched():
        return evaluate_gain_grid(policy, gains, ics, env=env, inner_loop=inner)

    res["batched (cold)"], rows = timed(batched)
    res["batched (warm)"], _ = timed(batched)
    if args.threads == 1 and (os.cpu_count() or 1) >= 2:
        torch.set_num_threads(2)
        res["batched (warm, 2 threads)"], _ = timed(batched)
        torch.set_num_threads(1)
    with contextlib.redirect_stdout(io.StringIO()):
        res["batched sweep job (+ JSON)"], _ = timed(lambda: jobs.sweep(scfg, tmp / "sweep",
                                                                          policy))
    if args.profile:
        prof = cProfile.Profile()
        prof.runcall(batched)
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)

    if not args.no_sequential:
        def sequential():
            for i, (w, z) in enumerate(pairs):
                tcfg = compose_settings("transfer", [*common, f"inner_loop.omega_n={w}",
                                                     f"inner_loop.zeta={z}"])
                jobs.transfer(tcfg, tmp / "seq" / str(i), policy)

        with contextlib.redirect_stdout(io.StringIO()):
            res["sequential transfer job x 99, in process"], _ = timed(sequential)

    if args.subprocess_jobs > 0:
        singles = [hydra_transfer(policy_path, [p], tmp / f"single{i}", args.n, args.steps)
                   for i, p in enumerate(pairs[: args.subprocess_jobs])]
        t1 = min(singles)
        t3 = hydra_transfer(policy_path, pairs[:3], tmp / "multi3", args.n, args.steps)
        per_job = max((t3 - hydra_transfer(policy_path, pairs[:1], tmp / "multi1", args.n,
                                           args.steps)) / 2, 0.0)
        res["Hydra multirun of 99 jobs (estimate)"] = t1 + len(pairs) * per_job
        res["process per job x 99 (estimate)"] = len(pairs) * sum(singles) / len(singles)
        print(f"single transfer process: {', '.join(f'{t:.2f}' for t in singles)} s; "
              f"multirun per-job time {per_job:.3f} s")

    base = res["batched (cold)"]
    width = max(map(len, res))
    print(f"{'case':<{width}} {'wall s':>8} {'/ batched cold':>15}")
    for name, t in res.items():
        print(f"{name:<{width}} {t:>8.2f} {t / base:>15.1f}")
    verdict = "meets" if base <= 5.0 else "misses"
    print(f"batched sweep {base:.2f} s ({verdict} the <= 5 s target)")
    for name in ("Hydra multirun of 99 jobs (estimate)",
                 "sequential transfer job x 99, in process"):
        if name in res:
            ratio = res[name] / base
            print(f"{name}: {ratio:.0f}x the batched sweep "
                  f"({'meets' if ratio >= 50 else 'misses'} the >= 50x target)")
    print(f"pairs diverged: {sum(r['diverged'] for r in rows)}")
    return res


if __name__ == "__main__":
    main()
