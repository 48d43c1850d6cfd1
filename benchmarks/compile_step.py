"""The compiled env step against the eager one (issue 14 item 2), ratios in one process.

Per batch: the closed loop's ``env.step`` (TorchRL), its eager :class:`~cascade_rl.envs.TensorStep`
and the same step under ``torch.compile(fullgraph=True)``, rounds interleaved; the compile time
(first call, a fresh env shape); and ``rollout_records`` of a closed loop with a random policy,
eager against ``compile=True``.

    python benchmarks/compile_step.py [--batches 64 4096 65536] [--steps 100] [--rounds 3]
"""

from __future__ import annotations

import argparse
import time

import torch

from cascade_rl.envs import TensorStep
from cascade_rl.evaluation.rollout import evaluation_initial_states, rollout_records
from cascade_rl.plants import get_plant
from cascade_rl.plants.quadrotor import make_closed_loop_env
from cascade_rl.policy.file import DeterministicPolicy
from cascade_rl.policy.network import make_actor


@torch.inference_mode()
def step_table(batches, steps, rounds):
    print(f"{'batch':>7s} {'compile s':>9s} {'env.step us':>12s} {'eager us':>9s} "
          f"{'compiled us':>12s} {'eager/env.step':>15s} {'compiled/eager':>15s}")
    for b in batches:
        env = make_closed_loop_env(b, omega_n=torch.linspace(2, 12, b), zeta=0.7, seed=0)
        td0 = env.reset()
        a = torch.rand(b, 2) * 0.2 - 0.1
        eager, comp = TensorStep(env), TensorStep(env, compile=True)
        t0 = time.perf_counter()
        comp(eager.carry(td0), a)
        t_compile = time.perf_counter() - t0
        best = {}
        for _ in range(rounds):
            for name in ("env.step", "eager", "compiled"):
                td, carry = td0, eager.carry(td0)
                t0 = time.perf_counter()
                for _ in range(steps):
                    if name == "env.step":
                        td = env.step(td.set("action", a))["next"]
                    else:
                        carry, _, _ = (eager if name == "eager" else comp)(carry, a)
                dt = (time.perf_counter() - t0) / steps
                best[name] = min(best.get(name, dt), dt)
        e, s, c = best["env.step"], best["eager"], best["compiled"]
        print(f"{b:7d} {t_compile:9.1f} {e * 1e6:12.0f} {s * 1e6:9.0f} {c * 1e6:12.0f} "
              f"{e / s:15.2f} {s / c:15.2f}")


def rollout_table(n, rounds):
    q = get_plant("quadrotor")
    policy = DeterministicPolicy(make_actor([-5.0, -0.1], [5.0, 0.1]))
    ics = evaluation_initial_states(q, n)
    env = make_closed_loop_env(n, omega_n=torch.linspace(2, 12, n), zeta=0.7, seed=0)
    t0 = time.perf_counter()
    rollout_records(env, policy, ics, plant=q, compile=True)
    first = time.perf_counter() - t0
    best = {}
    for _ in range(rounds):
        for comp in (False, True):
            t0 = time.perf_counter()
            rollout_records(env, policy, ics, plant=q, compile=comp)
            dt = time.perf_counter() - t0
            best[comp] = min(best.get(comp, dt), dt)
    print(f"rollout_records, closed loop, {n} envs x 200 steps: eager {best[False]:.2f} s, "
          f"compiled {best[True]:.2f} s ({best[False] / best[True]:.2f}x), first compiled call "
          f"{first:.1f} s (compile included)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[64, 4096, 65536])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--rollout-envs", type=int, default=9900)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread")
    step_table(args.batches, args.steps, args.rounds)
    rollout_table(args.rollout_envs, args.rounds)


if __name__ == "__main__":
    main()
