"""The certification path against the limit: a plain pure-torch rollout of the same physics and
MLP, written here, in one run (issue 28).

For each block size ``E`` (envs per block), ``--blocks`` blocks of ``E`` episodes of ``T`` steps
(the paper's quadrotor closed loop, gains spread over the paper's grid, the evaluation
distribution's initial states):

- ``library``: :func:`cascade_rl.evaluation.certification.run_block` — what ``sweep``/``certify``
  run per block (the env's tensor step, the policy on tensors, a running cost sum, the
  deferred finite check);
- ``plain``: the same closed loop and MLP written out below with no import of the package's
  physics or policy code (the weights are read from the policy file's state dict): per step
  the MLP, the squash, the action clip, the reference-rate filter, the PD law, the clips,
  semi-implicit Euler and the wall cost, nothing else.

Each is timed per CPU-second (``time.process_time``, one torch thread, in this process, the
two alternating block by block so the machine's load weighs on both alike) and in wall time on
all cores (``--workers`` processes: the library through its
:class:`~cascade_rl.evaluation.parallel.WorkerPool`, the plain rollout through a
``multiprocessing`` pool of its own). The failure flags of the two are compared (``agree``).

Usage::

    python benchmarks/certification_throughput.py --policy results/policy.pt
    python benchmarks/certification_throughput.py --policy P --sizes 2048 4096 16384 --blocks 4
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import platform
import time
from pathlib import Path

import torch

from cascade_rl.config.settings import compose_settings
from cascade_rl.evaluation.certification import Block, RoundDraws, run_block
from cascade_rl.evaluation.parallel import WorkerPool, default_workers
from cascade_rl.policy.file import load_eval_policy

# --------------------------------------------------------------------------- plain rollout
# The quadrotor's closed loop and the policy's MLP written out here (docs/spec.md §2-§3): no
# cascade_rl import is used in this section. float32 throughout, as the package.
F = torch.nn.functional


def plain_weights(policy, tanh: str = "torch") -> dict:
    """The MLP's tensors from the policy's state dict and its action box (data, not code):
    the observation scaling, the linear layers in order; with ``tanh="sigmoid"`` the layers
    rewritten for ``tanh z = 2 sigmoid(2z) - 1`` (a hidden unit is then ``sigmoid``)."""
    sd = {k: v.detach().clone() for k, v in policy.state_dict().items()}
    loc = next(v for k, v in sd.items() if k.endswith("loc") and v.ndim == 1 and v.numel() == 4)
    scale = next(v for k, v in sd.items() if k.endswith("scale") and v.ndim == 1
                 and v.numel() == 4)
    ws = sorted((k for k in sd if k.endswith(".weight") and sd[k].ndim == 2),
                key=lambda k: [int(p) if p.isdigit() else p for p in k.split(".")])
    layers = [(sd[k], sd[k[: -len("weight")] + "bias"]) for k in ws]
    if tanh == "sigmoid":  # s = sigmoid(2z) feeds the next layer as 2 s - 1
        folded = []
        for i, (wt, b) in enumerate(layers):
            wt, b = wt.double(), b.double()
            if i > 0:
                wt, b = 2 * wt, b - wt.sum(1)
            if i < len(layers) - 1:
                wt, b = 2 * wt, 2 * b
            folded.append((wt.float(), b.float()))
        layers = folded
    box = next(m.distribution_kwargs for m in policy.modules()
               if hasattr(m, "distribution_kwargs"))  # the action box the file declares
    return {"loc": loc, "scale": scale, "layers": layers, "tanh": tanh,
            "low": torch.as_tensor(box["low"]).float(),
            "high": torch.as_tensor(box["high"]).float()}


def plain_constants(env, loop) -> dict:
    """The closed loop's numbers: m = 1 kg, g = 9.81 m/s², J = 0.02 kg·m², dt = 0.05 s, the
    wall at p_x = 9 m, the config's bounds and filter time constant (float32-rounded)."""
    def f32(x):
        return float(torch.tensor(x, dtype=torch.float32))
    m, g, j, dt = f32(1.0), f32(9.81), f32(0.02), f32(0.05)
    hover = f32(m * g)
    return {"m": m, "g": g, "j": j, "dt": dt, "hover": hover,
            "a_f": f32(math.exp(-0.05 / loop.time_constant)),
            "f_low": f32(hover - env.dF_max), "f_high": f32(hover + env.dF_max),
            "df_max": env.dF_max, "theta_max": env.theta_max, "moment_max": loop.moment_max}


def plain_failures(w: dict, c: dict, omega_n, zeta, outer, steps: int) -> torch.Tensor:
    """``[E]`` bool: which episodes touch the wall, by the plain closed loop."""
    n = outer.shape[0]
    wn, z = omega_n.float()[:, None], zeta.float()[:, None]
    kp, kd = c["j"] * (wn * wn), (2 * c["j"] * z) * wn
    mid, half = (w["high"] + w["low"]) / 2, (w["high"] - w["low"]) / 2
    lim = 1.0 - torch.finfo(torch.float32).resolution
    inner, est, prev = torch.zeros(n, 2), torch.zeros(n, 1), torch.zeros(n, 1)
    failed = torch.zeros(n, dtype=torch.bool)
    layers = w["layers"]
    for t in range(steps):
        x = (outer - w["loc"]) / w["scale"]
        for wt, b in layers[:-1]:
            x = F.linear(x, wt, b)
            x = x.sigmoid_() if w["tanh"] == "sigmoid" else x.tanh_()
        a = mid + half * F.linear(x, *layers[-1]).tanh().clamp(-lim, lim)
        df = a[:, 0:1].clamp(-c["df_max"], c["df_max"])
        ref = a[:, 1:2].clamp(-c["theta_max"], c["theta_max"])
        if t == 0:
            prev = ref
        est = c["a_f"] * est + (1 - c["a_f"]) * ((ref - prev) / c["dt"])
        prev = ref
        theta, omega = inner[:, 0:1], inner[:, 1:2]
        moment = (-kp * (theta - ref) - kd * (omega - est)).clamp(-c["moment_max"],
                                                                 c["moment_max"])
        f = (df + c["hover"]).clamp(c["f_low"], c["f_high"]) / c["m"]
        vx = outer[:, 1:2] + f * torch.sin(theta) * c["dt"]
        vz = outer[:, 3:4] + (f * torch.cos(theta) - c["g"]) * c["dt"]
        omega = omega + moment / c["j"] * c["dt"]
        outer = torch.cat((outer[:, 0:1] + vx * c["dt"], vx, outer[:, 2:3] + vz * c["dt"], vz), 1)
        inner = torch.cat((theta + omega * c["dt"], omega), 1)
        failed |= outer[:, 0] > 9.0
    return failed


# ---------------------------------------------------------------------------------- blocks
def make_blocks(size: int, count: int, seed: int = 0):
    """``count`` blocks of ``size`` episodes: gains uniform over the paper's grid's span,
    initial states from the evaluation distribution (integer p_x in 1..8, p_z in 1..9,
    velocities U(-1, 1))."""
    g = torch.Generator().manual_seed(seed)
    out = []
    for i in range(count):
        wn = 2.0 + 10.0 * torch.rand(size, generator=g, dtype=torch.float64)
        z = 0.2 + 0.8 * torch.rand(size, generator=g, dtype=torch.float64)
        px = torch.randint(1, 9, (size,), generator=g).float()
        pz = torch.randint(1, 10, (size,), generator=g).float()
        v = torch.rand(size, 2, generator=g) * 2 - 1
        out.append((wn, z, torch.stack((px, v[:, 0], pz, v[:, 1]), 1), i))
    return out


def library_task(policy, cfg, block):
    wn, z, ics, i = block
    b = Block(1, i, torch.arange(wn.numel()), torch.arange(wn.numel()), seed=i)
    return (policy, cfg.env, cfg.inner_loop, {"omega_n": wn.float(), "zeta": z.float()}, b,
            RoundDraws(ics), "cpu", False, wn.numel())


_PLAIN = {}


def _plain_init(w, c, steps):
    torch.set_num_threads(1)
    _PLAIN.update(w=w, c=c, steps=steps)


def _plain_run(block):
    wn, z, ics, _ = block
    return plain_failures(_PLAIN["w"], _PLAIN["c"], wn, z, ics, _PLAIN["steps"])


def before_failures(policy, cfg, block):
    """The path this issue started from, for the ``before`` column: the figures' rollout
    (``rollout_records``: every per-step record, then ``episode_figures``) with the loaded
    policy run as a module (``load_eval_policy`` switched its log-prob off, after which the
    tensor path did not recognise it: a TensorDict per step)."""
    from tensordict.nn import TensorDictModule

    from cascade_rl.evaluation.rollout import episode_figures, rollout_records
    from cascade_rl.plants import get_plant

    plant = get_plant(cfg.env.plant)
    wn, z, ics, _ = block
    env = plant.closed_loop_env(cfg.env, cfg.inner_loop, (wn.numel(),),
                                     {"omega_n": wn.float(), "zeta": z.float()}, seed=0)
    module = TensorDictModule(policy.module, ["observation"], ["action"])
    records = rollout_records(env, module, ics, plant=plant, steps=cfg.env.max_steps)
    return episode_figures(records, plant)["failed"]


def per_cpu_second(policy, cfg, w, c, size: int, blocks: int, steps: int,
                   before: bool = False) -> dict:
    """Env-steps per CPU-second of both (and of the path before this issue with
    ``before``), alternating block by block, and their flags' match."""
    work = make_blocks(size, blocks + 1)
    run_block(library_task(policy, cfg, work[0]))  # warm-up (env built, caches)
    plain_failures(w, c, *work[0][:3], steps)
    lib = plain = old = 0.0
    agree = total = 0
    for block in work[1:]:
        if before:
            t = time.process_time()
            old_flags = before_failures(policy, cfg, block)
            old += time.process_time() - t
            agree -= int((old_flags != plain_failures(w, c, *block[:3], steps)).sum())
        t = time.process_time()
        a = run_block(library_task(policy, cfg, block))
        lib += time.process_time() - t
        t = time.process_time()
        b = plain_failures(w, c, *block[:3], steps)
        plain += time.process_time() - t
        agree += int((a == b).sum())
        total += a.numel()
    steps_all = size * blocks * steps
    return {"size": size, "library": steps_all / lib, "plain": steps_all / plain,
            "ratio": plain / lib, "agree": agree, "episodes": total,
            "before": steps_all / old if before else None}


def wall_all_cores(policy, cfg, w, c, size: int, blocks: int, steps: int,
                   workers: int) -> dict:
    work = make_blocks(size, blocks, seed=1)
    with WorkerPool(workers) as pool:
        pool.map(run_block, [library_task(policy, cfg, b) for b in work[:workers]])  # warm-up
        t = time.perf_counter()
        pool.map(run_block, [library_task(policy, cfg, b) for b in work])
        lib = time.perf_counter() - t
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(workers, initializer=_plain_init, initargs=(w, c, steps)) as pool:
        pool.map(_plain_run, work[:workers])
        t = time.perf_counter()
        pool.map(_plain_run, work)
        plain = time.perf_counter() - t
    steps_all = size * blocks * steps
    return {"size": size, "workers": workers, "library_wall_s": lib, "plain_wall_s": plain,
            "library": steps_all / lib, "plain": steps_all / plain, "ratio": plain / lib}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default="results/policy.pt")
    ap.add_argument("--sizes", type=int, nargs="+", default=[2048, 4096, 8192, 16384, 32768])
    ap.add_argument("--blocks", type=int, default=4, help="timed blocks per size")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--workers", type=int, default=0, help="0: one per core")
    ap.add_argument("--no-wall", action="store_true", help="only the per-CPU-second table")
    ap.add_argument("--tanh", choices=["sigmoid", "torch"], default="sigmoid",
                    help="the hidden tanh kernel of both (the library's `tanh` setting)")
    ap.add_argument("--before", action="store_true",
                    help="also time the path this issue started from (per CPU-second)")
    args = ap.parse_args(argv)
    if not Path(args.policy).is_file():
        ap.error(f"--policy {args.policy}: no such file")
    torch.set_num_threads(1)
    cfg = compose_settings("sweep", [f"policy={args.policy}", f"env.max_steps={args.steps}"])
    policy = load_eval_policy(args.policy, "cpu", env=cfg.env, tanh=args.tanh)
    w, c = plain_weights(policy, args.tanh), plain_constants(cfg.env, cfg.inner_loop)
    workers = args.workers or default_workers()
    print(f"# {platform.processor() or platform.machine()}, torch {torch.__version__}, "
          f"{default_workers()} cores, one torch thread per process; {args.blocks} blocks "
          f"x {args.steps} steps per size; hidden tanh kernel {args.tanh}")
    print("\n| envs per block | library env-steps / CPU-s | plain env-steps / CPU-s | "
          "library / plain | flags agree |" + (" before env-steps / CPU-s | before / plain |"
                                               if args.before else ""))
    print("| ---: | ---: | ---: | ---: | ---: |" + (" ---: | ---: |" if args.before else ""))
    for size in args.sizes:
        r = per_cpu_second(policy, cfg, w, c, size, args.blocks, args.steps, args.before)
        extra = (f" {r['before']:.3g} | {r['before'] / r['plain']:.2f} |" if args.before
                 else "")
        print(f"| {size} | {r['library']:.3g} | {r['plain']:.3g} | **{r['ratio']:.2f}** | "
              f"{r['agree']} / {r['episodes']} |" + extra, flush=True)
    if args.no_wall:
        return
    print("\n| envs per block | workers | library wall (s) | plain wall (s) | library "
          "env-steps / s | plain env-steps / s | library / plain |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for size in args.sizes:
        r = wall_all_cores(policy, cfg, w, c, size, max(args.blocks, 2 * workers), args.steps,
                           workers)
        print(f"| {size} | {workers} | {r['library_wall_s']:.2f} | {r['plain_wall_s']:.2f} | "
              f"{r['library']:.3g} | {r['plain']:.3g} | **{r['ratio']:.2f}** |", flush=True)


if __name__ == "__main__":
    main()
