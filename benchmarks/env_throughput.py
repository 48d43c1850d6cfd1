"""Env-step throughput: raw batched physics vs the TorchRL envs, at several batch sizes.

Measures env-steps/s (``steps * batch / seconds``) of

- ``raw reduced physics``: a plain-tensor loop of the reduced model (random ``[dF, theta*]``,
  clip, :func:`~cascade_rl.plants.quadrotor.physics.outer_step`, reward, cost, step counter);
- ``raw closed-loop physics``: the same for the closed loop (random action, clip, reference-rate
  filter, PD law, plant-action clip, ``outer_step`` + ``inner_step``, reward, cost), i.e. what
  ``make_closed_loop_env`` computes, without TorchRL. This is the baseline of the ``/raw CL``
  column;
- ``reduced env, rollout``: ``ReducedQuadrotorEnv(...).rollout(T, break_when_any_done=False)``
  with the random policy (``policy=None``: ``env.rand_action``);
- ``closed-loop env, rollout``: the same on ``make_closed_loop_env(...)``;
- variants that cut TorchRL overhead without touching the env code: the loop ``rollout`` runs
  (``env.step_and_maybe_reset``) written out, keeping every step in a
  ``LazyStackedTensorDict`` (same data, no final ``torch.stack`` copy) or storing nothing, and a
  loop on ``env._step`` (skips ``EnvBase.step``'s checks, done completion and ``step_mdp``;
  nothing stored, private API: for profiling only).

Every run starts from a reset and lasts ``--steps`` steps; the envs get ``max_steps = --steps``
so no row pays for mid-run resets. Each figure is the best of a few timed runs after a short
warm-up. ``/raw CL`` is the ratio to raw closed-loop physics at the same batch size, ``/raw
same`` the ratio to the raw physics of the same model (reduced rows to raw reduced physics).

Usage::

    python benchmarks/env_throughput.py                   # 1 thread, 200 steps
    python benchmarks/env_throughput.py --threads 2 --batches 1 4096 --steps 100
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import torch
from tensordict import LazyStackedTensorDict

from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv, make_closed_loop_env
from cascade_rl.plants.quadrotor import physics as quad

DF_MAX, THETA_MAX, MOMENT_MAX = 5.0, 0.5, 10.0
OMEGA_N, ZETA, TIME_CONSTANT = 6.0, 0.7, 0.1


# ------------------------------------------------------------------------------ raw physics
def raw_reduced(batch: int, steps: int) -> None:
    """The reduced model as plain tensor ops (no TorchRL, no tensordict)."""
    p, task = quad.QuadrotorParams(), quad.QuadrotorTask()
    g = torch.Generator().manual_seed(0)
    high = torch.tensor([DF_MAX, THETA_MAX])
    obs = quad.sample_initial_state((batch,), g)
    step_count = torch.zeros(batch, 1, dtype=torch.int64)
    hover = p.hover_thrust
    for _ in range(steps):
        a = (torch.rand(batch, 2, generator=g) * 2 - 1) * high
        a = torch.clamp(a, -high, high)
        obs = quad.outer_step(obs, hover + a[:, 0:1], a[:, 1:2], p)
        quad.reward(obs, task), quad.cost(obs, task)
        step_count = step_count + 1
        step_count >= steps  # noqa: B015 (the truncation flag, as the env computes it)


def raw_closed_loop(batch: int, steps: int) -> None:
    """The closed loop (filter + PD + full plant) as plain tensor ops."""
    p, task = quad.QuadrotorParams(), quad.QuadrotorTask()
    g = torch.Generator().manual_seed(0)
    high = torch.tensor([DF_MAX, THETA_MAX])
    hover = float(p.hover_thrust)
    u_low = torch.tensor([hover - DF_MAX, -MOMENT_MAX])
    u_high = torch.tensor([hover + DF_MAX, MOMENT_MAX])
    dt = float(p.dt)
    a_f = math.exp(-dt / TIME_CONSTANT)
    kp, kd = p.inertia * OMEGA_N**2, 2 * p.inertia * ZETA * OMEGA_N
    obs = quad.sample_initial_state((batch,), g)
    inner = torch.zeros(batch, 2)
    est, prev = torch.zeros(batch, 1), torch.zeros(batch, 1)
    init = torch.ones(batch, 1, dtype=torch.bool)
    step_count = torch.zeros(batch, 1, dtype=torch.int64)
    for _ in range(steps):
        a = (torch.rand(batch, 2, generator=g) * 2 - 1) * high
        a = torch.clamp(a, -high, high)
        ref = a[:, 1:2]
        prev = torch.where(init, ref, prev)  # reset_mode="hold"
        est = a_f * est + (1 - a_f) * (ref - prev) / dt
        prev, init = ref, torch.zeros_like(init)
        moment = -kp * (inner[:, 0:1] - ref) - kd * (inner[:, 1:2] - est)
        u = torch.clamp(torch.cat((hover + a[:, 0:1], moment), -1), u_low, u_high)
        obs = quad.outer_step(obs, u[:, 0:1], inner[:, 0:1], p)
        inner = quad.inner_step(inner, u[:, 1:2], p)
        (inner[:, 0:1] - ref).abs()  # tracking error, as the env reports it
        quad.reward(obs, task), quad.cost(obs, task)
        step_count = step_count + 1
        step_count >= steps  # noqa: B015


# ------------------------------------------------------------------------------ TorchRL envs
def make_reduced(batch: int, steps: int):
    return ReducedQuadrotorEnv(batch_size=[batch], max_steps=steps, seed=0)


def make_closed(batch: int, steps: int):
    return make_closed_loop_env(
        batch, OMEGA_N, ZETA, max_steps=steps, time_constant=TIME_CONSTANT, seed=0
    )


def rollout(env, steps: int, **kwargs) -> None:
    env.rollout(steps, break_when_any_done=False, **kwargs)


def manual_loop(env, steps: int, store: bool) -> LazyStackedTensorDict | None:
    """``env.step_and_maybe_reset`` (``step`` + ``step_mdp``), the loop ``rollout`` runs.

    ``store=True`` keeps every step and returns the lazy stack ``[*B, T]``: the same entries as
    ``env.rollout(T, break_when_any_done=False)`` without its final ``torch.stack`` copy
    (``rollout(return_contiguous=False)`` does not avoid it: it dense-stacks when the keys match).
    """
    td, out = env.reset(), []
    for _ in range(steps):
        step, td = env.step_and_maybe_reset(env.rand_action(td))
        if store:
            out.append(step)
    return LazyStackedTensorDict(*out, stack_dim=len(env.batch_size)) if store else None


def private_step_loop(env, steps: int) -> None:
    """``env._step`` directly: transforms + plant, no ``EnvBase.step`` bookkeeping."""
    td = env.reset()
    for _ in range(steps):
        td = env._step(env.rand_action(td))


# name -> (model, setup(batch, steps) -> run(steps)); model picks the "/raw same" baseline
Case = tuple[str, Callable[[int, int], Callable[[int], None]]]
CASES: dict[str, Case] = {
    "raw reduced physics": ("reduced", lambda b, s: lambda n: raw_reduced(b, n)),
    "raw closed-loop physics": ("closed", lambda b, s: lambda n: raw_closed_loop(b, n)),
    "reduced env, rollout": (
        "reduced",
        lambda b, s: (lambda env: lambda n: rollout(env, n))(make_reduced(b, s)),
    ),
    "closed-loop env, rollout": (
        "closed",
        lambda b, s: (lambda env: lambda n: rollout(env, n))(make_closed(b, s)),
    ),
    "closed-loop, step loop + lazy stack": (
        "closed",
        lambda b, s: (lambda env: lambda n: manual_loop(env, n, True))(make_closed(b, s)),
    ),
    "closed-loop, step loop, not stored": (
        "closed",
        lambda b, s: (lambda env: lambda n: manual_loop(env, n, False))(make_closed(b, s)),
    ),
    "closed-loop, env._step loop": (
        "closed",
        lambda b, s: (lambda env: lambda n: private_step_loop(env, n))(make_closed(b, s)),
    ),
}
RAW = {"reduced": "raw reduced physics", "closed": "raw closed-loop physics"}


def measure(setup, batch: int, steps: int, repeats: int) -> float:
    """Best env-steps/s over ``repeats`` timed runs, after a short warm-up run."""
    run = setup(batch, steps)
    run(min(steps, 5))
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(steps)
        best = min(best, time.perf_counter() - t0)
    return steps * batch / best


def main(argv: list[str] | None = None) -> dict[tuple[str, int], float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    parser.add_argument("--steps", type=int, default=200, help="steps per run (and max_steps)")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 256, 4096, 65536])
    parser.add_argument(
        "--repeats", type=int, default=3, help="timed runs per figure for batches <= 4096"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, threads {torch.get_num_threads()}, steps {args.steps}, "
        f"batches {args.batches}"
    )

    results: dict[tuple[str, int], float] = {}
    for batch in args.batches:
        repeats = args.repeats if batch <= 4096 else 1
        for name, (_, setup) in CASES.items():
            results[name, batch] = measure(setup, batch, args.steps, repeats)

    width = max(map(len, CASES))
    header = f"{'case':<{width}} {'batch':>6} {'env-steps/s':>12} {'/raw CL':>8} {'/raw same':>9}"
    print(header)
    print("-" * len(header))
    for batch in args.batches:
        for name, (model, _) in CASES.items():
            sps = results[name, batch]
            cl = sps / results[RAW["closed"], batch]
            same = sps / results[RAW[model], batch]
            print(f"{name:<{width}} {batch:>6} {sps:>12.3e} {cl:>8.2f} {same:>9.2f}")
        print()
    ratio = (
        results["closed-loop env, rollout", 4096] / results[RAW["closed"], 4096]
        if (4096 in args.batches)
        else None
    )
    if ratio is not None:
        verdict = "meets" if ratio >= 0.5 else "misses"
        print(
            f"closed-loop rollout / raw closed-loop physics at batch 4096: {ratio:.2f} "
            f"({verdict} the >= 0.5 target)"
        )
    return results


if __name__ == "__main__":
    main()
