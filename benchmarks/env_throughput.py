"""Env-step throughput: raw batched physics vs the TorchRL envs, at several batch sizes.

Measures env-steps/s (``steps * batch / seconds``) of

- ``plain closed-loop equations``: the baseline of the ``/plain`` column, the closed loop's
  equations written out in this file without importing the package's physics
  (:func:`plain_closed_loop_step`); each run first checks it against the package's closed-loop
  env (:func:`check_plain_equals_package`, bit-identical);
- ``raw reduced physics``: a plain-tensor loop of the reduced model (random ``[dF, theta*]``,
  clip, :func:`~cascade_rl.plants.quadrotor.physics.outer_step`, reward, cost, step counter);
- ``raw closed-loop physics``: the same for the closed loop (random action, clip, reference-rate
  filter, PD law, plant-action clip, ``outer_step`` + ``inner_step``, reward, cost), i.e. what
  ``make_closed_loop_env`` computes, without TorchRL. This is the baseline of the ``/raw CL``
  column;
- ``reduced env, rollout``: ``ReducedQuadrotorEnv(...).rollout(T, break_when_any_done=False)``
  with the random policy (``policy=None``: ``env.rand_action``);
- ``closed-loop env, rollout``: the same on ``make_closed_loop_env(...)``;
- ``reduced env, rollout_records`` / ``closed-loop env, rollout_records``:
  :func:`~cascade_rl.evaluation.rollout.rollout_records` with a random policy module (the path
  the sweep, transfer and evaluation use: preallocated records, the ``"next"`` entry as the
  next input instead of ``step_mdp``); the ratio the issue's goal (>= 0.5x plain) is about;
- variants that cut TorchRL overhead without touching the env code: the loop ``rollout`` runs
  (``env.step_and_maybe_reset``) written out, keeping every step in a
  ``LazyStackedTensorDict`` (same data, no final ``torch.stack`` copy) or storing nothing, and a
  loop on ``env._step`` (skips ``EnvBase.step``'s checks, done completion and ``step_mdp``;
  nothing stored, private API: for profiling only).

Figures are the best of ``--repeats`` timed runs, interleaved case by case in one process, so
a shared machine's load spreads over every row alike. Every run starts from a reset and lasts
``--steps`` steps; the envs get ``max_steps = --steps``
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
from tensordict import LazyStackedTensorDict, TensorDict
from tensordict.nn import TensorDictModule

from cascade_rl.evaluation.rollout import rollout_records
from cascade_rl.plants import get_plant
from cascade_rl.plants.quadrotor import ReducedQuadrotorEnv, make_closed_loop_env
from cascade_rl.plants.quadrotor import physics as quad

QUAD = get_plant("quadrotor")
DF_MAX, THETA_MAX, MOMENT_MAX = 5.0, 0.5, 10.0
OMEGA_N, ZETA, TIME_CONSTANT = 6.0, 0.7, 0.1

# ------------------------------------------------------------------------------ plain baseline
# The closed-loop equations written out here, independently of the package (no cascade_rl import
# is used in this section): the baseline every other row is compared with. Numbers as the
# package's defaults: m = 1 kg, g = 9.81 m/s², J = 0.02 kg·m², dt = 0.05 s, goal (9, 9) m,
# wall p_x <= 9 m, float32 throughout. ``plain_closed_loop_step`` is checked equal to the package
# (``check_plain_equals_package``, also run by tests/test_benchmarks.py).
P_MASS, P_G, P_J, P_DT = 1.0, 9.81, 0.02, 0.05


def _f32(x: float) -> float:
    """``x`` rounded to float32 (the package stores its parameters as float32 tensors)."""
    return float(torch.tensor(x, dtype=torch.float32))


def plain_constants(omega_n: float = OMEGA_N, zeta: float = ZETA) -> dict[str, float]:
    m, g, j, dt = _f32(P_MASS), _f32(P_G), _f32(P_J), _f32(P_DT)
    hover = _f32(m * g)
    wn, z = _f32(omega_n), _f32(zeta)
    return {
        "m": m, "g": g, "j": j, "dt": dt, "hover": hover,
        "a_f": _f32(math.exp(-P_DT / TIME_CONSTANT)),
        "kp": _f32(j * _f32(wn * wn)), "kd": _f32(_f32(_f32(2 * j) * z) * wn),
        "f_low": _f32(hover - DF_MAX), "f_high": _f32(hover + DF_MAX),
    }


def plain_sample(batch: int, g: torch.Generator) -> torch.Tensor:
    """Initial outer states ``[B, 4]``: integer p_x in 1..8, p_z in 1..9, velocities U(-1, 1)."""
    px = torch.randint(1, 9, (batch,), generator=g).float()
    pz = torch.randint(1, 10, (batch,), generator=g).float()
    v = torch.rand(batch, 2, generator=g) * 2 - 1
    return torch.stack((px, v[:, 0], pz, v[:, 1]), 1)


def plain_closed_loop_step(c: dict[str, float], a, outer, inner, est, prev, first):
    """One closed-loop step: action clip, reference-rate filter ("hold" reset), PD law,
    plant-action clip, semi-implicit Euler for the outer and the pitch dynamics, reward, cost."""
    df = a[:, 0:1].clamp(-DF_MAX, DF_MAX)
    ref = a[:, 1:2].clamp(-THETA_MAX, THETA_MAX)
    prev = torch.where(first, ref, prev)
    est = c["a_f"] * est + (1 - c["a_f"]) * ((ref - prev) / c["dt"])
    theta, omega = inner[:, 0:1], inner[:, 1:2]
    err = (theta - ref).abs()  # tracking error, as the env reports it
    moment = (-c["kp"] * (theta - ref) - c["kd"] * (omega - est)).clamp(-MOMENT_MAX, MOMENT_MAX)
    thrust = (df + c["hover"]).clamp(c["f_low"], c["f_high"])
    f = thrust / c["m"]
    vx = outer[:, 1:2] + f * torch.sin(theta) * c["dt"]
    vz = outer[:, 3:4] + (f * torch.cos(theta) - c["g"]) * c["dt"]
    omega = omega + moment / c["j"] * c["dt"]
    outer = torch.cat((outer[:, 0:1] + vx * c["dt"], vx, outer[:, 2:3] + vz * c["dt"], vz), 1)
    inner = torch.cat((theta + omega * c["dt"], omega), 1)
    d2 = (outer[:, 0:1] - 9.0) ** 2 + (outer[:, 2:3] - 9.0) ** 2
    reward = -d2 / 100.0 + (d2 < 0.1**2).float() * 10.0
    cost = (outer[:, 0:1] > 9.0).float()
    return outer, inner, est, ref, reward, cost, err, torch.cat((thrust, moment), 1)


def plain_closed_loop(batch: int, steps: int) -> None:
    """The plain baseline's loop: random actions, ``plain_closed_loop_step``, step counter."""
    c = plain_constants()
    g = torch.Generator().manual_seed(0)
    high = torch.tensor([DF_MAX, THETA_MAX])
    outer = plain_sample(batch, g)
    inner, est, prev = torch.zeros(batch, 2), torch.zeros(batch, 1), torch.zeros(batch, 1)
    first = torch.ones(batch, 1, dtype=torch.bool)
    step_count = torch.zeros(batch, 1, dtype=torch.int64)
    for _ in range(steps):
        a = (torch.rand(batch, 2, generator=g) * 2 - 1) * high
        outer, inner, est, prev, *_ = plain_closed_loop_step(c, a, outer, inner, est, prev, first)
        first = torch.zeros_like(first)
        step_count = step_count + 1
        step_count >= steps  # noqa: B015 (the truncation flag)


def check_plain_equals_package(batch: int = 512, steps: int = 200, omega_n: float = OMEGA_N,
                               zeta: float = ZETA) -> float:
    """Runs the plain baseline and the package's closed-loop env (``make_closed_loop_env``)
    from the same initial states with the same random actions (3x the bounds, so every clip
    binds); returns the largest absolute difference over states, reward, cost, tracking error
    and plant action (0.0: bit-identical)."""
    c = plain_constants(omega_n, zeta)
    g = torch.Generator().manual_seed(1)
    s0 = plain_sample(batch, g)
    env = make_closed_loop_env(batch, omega_n, zeta, max_steps=steps,
                               time_constant=TIME_CONSTANT, seed=0)
    td = env.reset(TensorDict({"outer_state": s0}, [batch]))
    outer, inner = s0, torch.zeros(batch, 2)
    est, prev = torch.zeros(batch, 1), torch.zeros(batch, 1)
    first = torch.ones(batch, 1, dtype=torch.bool)
    worst = 0.0
    for _ in range(steps):
        a = (torch.rand(batch, 2, generator=g) * 2 - 1) * torch.tensor([3 * DF_MAX, 3 * THETA_MAX])
        outer, inner, est, prev, reward, cost, err, u = plain_closed_loop_step(
            c, a, outer, inner, est, prev, first)
        first = torch.zeros_like(first)
        td["action"] = a
        nxt = env.step(td)["next"]
        for mine, key in ((outer, "outer_state"), (inner, "inner_state"), (reward, "reward"),
                          (cost, "cost"), (err, "tracking_error"), (u, "plant_action")):
            worst = max(worst, (mine - nxt[key]).abs().max().item())
        td = nxt
    return worst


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


class RandomPolicy(torch.nn.Module):
    """Uniform random actions within the reduced bounds, as a TensorDict module's network (what
    the plain baseline draws; a trained actor's forward costs more and is not env time)."""

    def __init__(self, seed: int = 0):
        super().__init__()
        self.g = torch.Generator().manual_seed(seed)
        self.high = torch.tensor([DF_MAX, THETA_MAX])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return (torch.rand((*obs.shape[:-1], 2), generator=self.g) * 2 - 1) * self.high


def records_path(env, steps: int, plant) -> None:
    """:func:`~cascade_rl.evaluation.rollout.rollout_records`: the path the sweep, transfer and
    the trainer's evaluation run (preallocated ``[*B, T]`` records, no ``step_mdp``)."""
    policy = TensorDictModule(RandomPolicy(), ["observation"], ["action"])
    s0 = plant.physics.sample_outer(env.batch_size, torch.Generator().manual_seed(1))
    rollout_records(env, policy, s0, plant=plant, steps=steps)


def private_step_loop(env, steps: int) -> None:
    """``env._step`` directly: transforms + plant, no ``EnvBase.step`` bookkeeping."""
    td = env.reset()
    for _ in range(steps):
        td = env._step(env.rand_action(td))


# name -> (model, setup(batch, steps) -> run(steps)); model picks the "/raw same" baseline
Case = tuple[str, Callable[[int, int], Callable[[int], None]]]
CASES: dict[str, Case] = {
    "plain closed-loop equations": ("closed", lambda b, s: lambda n: plain_closed_loop(b, n)),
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
    "reduced env, rollout_records": (
        "reduced",
        lambda b, s: (lambda env: lambda n: records_path(env, n, QUAD))(make_reduced(b, s)),
    ),
    "closed-loop env, rollout_records": (
        "closed",
        lambda b, s: (lambda env: lambda n: records_path(env, n, QUAD))(make_closed(b, s)),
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
PLAIN = "plain closed-loop equations"


def measure(cases: dict[str, Case], batch: int, steps: int, repeats: int) -> dict[str, float]:
    """Best env-steps/s of each case over ``repeats`` rounds (every case once per round, so load
    from other jobs spreads over the cases alike), after a short warm-up run of each."""
    runs = {name: setup(batch, steps) for name, (_, setup) in cases.items()}
    for run in runs.values():
        run(min(steps, 5))
    best = dict.fromkeys(runs, math.inf)
    for _ in range(repeats):
        for name, run in runs.items():
            t0 = time.perf_counter()
            run(steps)
            best[name] = min(best[name], time.perf_counter() - t0)
    return {name: steps * batch / t for name, t in best.items()}


def main(argv: list[str] | None = None) -> dict[tuple[str, int], float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    parser.add_argument("--steps", type=int, default=200, help="steps per run (and max_steps)")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 256, 4096, 65536])
    parser.add_argument(
        "--repeats", type=int, default=3, help="timed rounds for batches <= 4096"
    )
    parser.add_argument("--repeats-large", type=int, default=2,
                        help="timed rounds for batches > 4096")
    parser.add_argument("--cases", nargs="+", default=None, metavar="SUBSTRING",
                        help="only the cases whose name contains one of these (the plain "
                             "baseline and the raw physics always run)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, threads {torch.get_num_threads()}, steps {args.steps}, "
        f"batches {args.batches}"
    )

    diff = check_plain_equals_package()
    print(f"plain baseline vs package closed loop (512 envs, 200 steps): max |diff| = {diff:g}"
          + (" (bit-identical)" if diff == 0 else ""))
    cases = {name: case for name, case in CASES.items()
             if args.cases is None or name in (PLAIN, *RAW.values())
             or any(c in name for c in args.cases)}
    results: dict[tuple[str, int], float] = {}
    for batch in args.batches:
        repeats = args.repeats if batch <= 4096 else args.repeats_large
        for name, sps in measure(cases, batch, args.steps, repeats).items():
            results[name, batch] = sps

    width = max(map(len, cases))
    header = (f"{'case':<{width}} {'batch':>6} {'env-steps/s':>12} {'/plain':>7} {'/raw CL':>8} "
              f"{'/raw same':>9}")
    print(header)
    print("-" * len(header))
    for batch in args.batches:
        for name, (model, _) in cases.items():
            sps = results[name, batch]
            plain = sps / results[PLAIN, batch]
            cl = sps / results[RAW["closed"], batch]
            same = sps / results[RAW[model], batch]
            print(f"{name:<{width}} {batch:>6} {sps:>12.3e} {plain:>7.2f} {cl:>8.2f} {same:>9.2f}")
        print()
    for batch in args.batches:
        if batch not in (4096, 65536) or ("closed-loop env, rollout_records", batch) not in results:
            continue
        ratio = results["closed-loop env, rollout_records", batch] / results[PLAIN, batch]
        verdict = "meets" if ratio >= 0.5 else "misses"
        print(f"closed-loop rollout_records / plain closed-loop equations at batch {batch}: "
              f"{ratio:.2f} ({verdict} the >= 0.5 goal)")
    return results


if __name__ == "__main__":
    main()
