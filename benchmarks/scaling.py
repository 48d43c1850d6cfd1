"""Cost as work grows: env throughput and peak memory against batch, sweep time against N and
grid size, and the default sweep's whole-process time.

Three tables, each figure from a fresh subprocess (so the peak memory of one run is not hidden
by an earlier, larger one):

- ``env``: the closed-loop env through
  :func:`~cascade_rl.evaluation.rollout.rollout_records` (the sweep's path; random policy
  module, ``--steps`` steps) at each batch size, with the plain closed-loop equations of
  ``benchmarks/env_throughput.py`` run in the same process as the ratio's baseline; peak memory
  is the growth of the process's maximum resident set size (``resource.getrusage``
  ``ru_maxrss``) over the rollout, after the imports;
- ``sweep``: :func:`~cascade_rl.evaluation.gain_grid.evaluate_gain_grid` (reduced model +
  closed-loop grid + bound terms, first call in the process) against N initial conditions on
  the paper's 99-pair grid, and against the number of gain pairs at N = 100;
- ``process``: ``python -m cascade_rl.sweep`` (the 99 × 100 × 200 default) as a whole process,
  with the interpreter start (``python -c pass``) and the imports timed apart.

Usage::

    python benchmarks/scaling.py                          # every table (~5 minutes on 2 cores)
    python benchmarks/scaling.py --tables env --batches 1 256 4096
    python benchmarks/scaling.py --tables sweep --n 100 1000 --pairs 1 9 99
    python benchmarks/scaling.py --policy results/policy.pt --tables process
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


# ---------------------------------------------------------------------- one measurement each
def one_env(batch: int, steps: int, repeats: int) -> dict:
    import torch

    torch.set_num_threads(1)
    bench = _load("env_throughput")
    env = bench.make_closed(batch, steps)
    rss0 = _maxrss_mb()
    bench.records_path(env, min(steps, 5), bench.QUAD)  # warm-up
    t_env = _best(lambda: bench.records_path(env, steps, bench.QUAD), repeats)
    peak = _maxrss_mb() - rss0
    bench.plain_closed_loop(batch, min(steps, 5))
    t_plain = _best(lambda: bench.plain_closed_loop(batch, steps), repeats)
    return {"batch": batch, "steps": steps, "env_sps": batch * steps / t_env,
            "plain_sps": batch * steps / t_plain, "peak_mb": peak}


def one_sweep(n: int, pairs: int, steps: int, policy: str) -> dict:
    import torch

    from cascade_rl.config.settings import compose_settings
    from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
    from cascade_rl.evaluation.rollout import evaluation_initial_states
    from cascade_rl.plants import get_plant
    from cascade_rl.policy.file import load_eval_policy

    torch.set_num_threads(1)
    sweep_bench = _load("sweep_throughput")
    grid = list(itertools.product(sweep_bench.OMEGA_N, sweep_bench.ZETA))
    chosen = [grid[round(i * (len(grid) - 1) / max(pairs - 1, 1))] for i in range(pairs)]
    scfg = compose_settings("sweep", [f"policy={policy}", f"env.max_steps={steps}",
                                      f"eval.num_initial_states={n}"])
    pol = load_eval_policy(policy)
    ics = evaluation_initial_states(get_plant("quadrotor"), n)
    gains = {"omega_n": [w for w, _ in chosen], "zeta": [z for _, z in chosen]}
    rss0 = _maxrss_mb()
    t0 = time.perf_counter()
    evaluate_gain_grid(pol, gains, ics, env=scfg.env, inner_loop=scfg.inner_loop)
    t = time.perf_counter() - t0
    return {"n": n, "pairs": pairs, "steps": steps, "seconds": t,
            "env_sps": pairs * n * steps / t, "peak_mb": _maxrss_mb() - rss0}


def _child(*args: str) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, __file__, "--one", *args], capture_output=True,
                         text=True, env=env, cwd=ROOT)
    if out.returncode:
        raise RuntimeError(f"{args} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _wall(cmd: list[str], repeats: int) -> float:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}

    def run():
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
        if proc.returncode:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")

    return _best(run, repeats)


# ---------------------------------------------------------------------------------- tables
def env_table(batches: list[int], steps: int) -> list[dict]:
    print(f"\nclosed-loop env through rollout_records, {steps} steps, vs the plain equations "
          "in the same process")
    print(f"{'batch':>7} {'env-steps/s':>12} {'plain':>11} {'ratio':>6} {'peak MB':>8} "
          f"{'B/env-step':>10}")
    rows = []
    for b in batches:
        r = _child("env", str(b), str(steps), str(3 if b <= 4096 else 1))
        per = r["peak_mb"] * 2**20 / (b * steps)
        print(f"{b:>7} {r['env_sps']:>12.3e} {r['plain_sps']:>11.3e} "
              f"{r['env_sps'] / r['plain_sps']:>6.2f} {r['peak_mb']:>8.1f} {per:>10.1f}")
        rows.append(r)
    return rows


def sweep_table(ns: list[int], pairs: list[int], steps: int, policy: str) -> list[dict]:
    print(f"\nevaluate_gain_grid (first call in a fresh process), {steps} steps")
    print(f"{'N':>6} {'pairs':>5} {'seconds':>8} {'env-steps/s':>12} {'s / (pair*N)':>13} "
          f"{'peak MB':>8}")
    rows = []
    for n, g in [(n, 99) for n in ns] + [(100, g) for g in pairs if g != 99 or 100 not in ns]:
        r = _child("sweep", str(n), str(g), str(steps), policy)
        print(f"{n:>6} {g:>5} {r['seconds']:>8.2f} {r['env_sps']:>12.3e} "
              f"{r['seconds'] / (g * n) * 1e6:>11.1f}us {r['peak_mb']:>8.1f}")
        rows.append(r)
    return rows


def process_table(policy: str, repeats: int) -> dict:
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        res = {
            "interpreter start (python -c pass)": _wall([py, "-c", "pass"], repeats),
            "imports (python -c 'import cascade_rl.sweep')":
                _wall([py, "-c", "import cascade_rl.sweep"], repeats),
            "python -m cascade_rl.sweep (99 x 100 x 200)":
                _wall([py, "-m", "cascade_rl.sweep", f"policy={policy}",
                       f"hydra.run.dir={tmp}/sweep"], repeats),
        }
    total = res["python -m cascade_rl.sweep (99 x 100 x 200)"]
    res["sweep process minus interpreter start"] = total - res[
        "interpreter start (python -c pass)"]
    print(f"\nwhole process, best of {repeats}")
    for k, v in res.items():
        print(f"  {k:<48} {v:6.2f} s")
    return res


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tables", nargs="+", default=["env", "sweep", "process"],
                        choices=["env", "sweep", "process"])
    parser.add_argument("--batches", type=int, nargs="+",
                        default=[1, 16, 256, 4096, 65536, 262144])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--n", type=int, nargs="+", default=[100, 1000, 10000])
    parser.add_argument("--pairs", type=int, nargs="+", default=[1, 9, 33, 99])
    parser.add_argument("--policy", help="policy file (default: an untrained, seeded one)")
    parser.add_argument("--repeats", type=int, default=3, help="whole-process runs")
    parser.add_argument("--one", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one:  # internal: one measurement in this (fresh) process, printed as JSON
        kind, *rest = args.one
        if kind == "env":
            out = one_env(*map(int, rest))
        else:
            out = one_sweep(int(rest[0]), int(rest[1]), int(rest[2]), rest[3])
        print(json.dumps(out))
        return out
    import torch

    policy = args.policy
    if policy is None:
        policy = str(_load("sweep_throughput").make_policy_file(
            Path(tempfile.mkdtemp(prefix="scaling_")) / "policy.pt"))
    print(f"torch {torch.__version__}, 1 torch thread per process, {os.cpu_count()} cores, "
          f"policy {policy}")
    out = {}
    if "env" in args.tables:
        out["env"] = env_table(args.batches, args.steps)
    if "sweep" in args.tables:
        out["sweep"] = sweep_table(args.n, args.pairs, args.steps, policy)
    if "process" in args.tables:
        out["process"] = process_table(policy, args.repeats)
    return out


if __name__ == "__main__":
    main()
