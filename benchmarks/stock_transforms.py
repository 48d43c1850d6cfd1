"""The tensor step on an env in stock TorchRL observation transforms, against ``env.step``.

TorchRL's PPO recipe wraps its env in ``ObservationNorm``/``VecNorm``; the tensor step serves
such an env by running those transforms through TorchRL after its own step
(``cascade_rl/envs/step.py``). Per batch and wrapping (none, ``ObservationNorm``, ``VecNorm``
(``new_api=True``, statistics updated every step), both), on the quadrotor's closed loop: the
time per step of ``env.step`` and of the eager and the compiled :class:`~cascade_rl.envs.TensorStep`
(twin envs built alike, rounds interleaved in one process so the ratios share the machine's load),
and a check that the eager step's observations equal ``env.step``'s bit for bit.

    python benchmarks/stock_transforms.py [--batches 64 4096] [--steps 100] [--rounds 3]
"""

from __future__ import annotations

import argparse
import time
import warnings

import torch
from torchrl.envs import Compose, ObservationNorm, TransformedEnv, VecNorm

from cascade_rl.envs import TensorStep
from cascade_rl.plants.quadrotor import make_closed_loop_env

WRAPPINGS = ("none", "ObservationNorm", "VecNorm", "both")


def make(batch: int, wrapping: str):
    """The closed loop of ``batch`` envs (gains spread over the grid) in ``wrapping``."""
    env = make_closed_loop_env(batch, omega_n=torch.linspace(2, 12, batch), zeta=0.7, seed=0)
    stock = []
    if wrapping in ("ObservationNorm", "both"):
        stock.append(ObservationNorm(loc=torch.tensor([4.0, 0.0, 5.0, 0.0]),
                                     scale=torch.tensor([3.0, 1.0, 4.0, 1.0]),
                                     in_keys=["observation"]))
    if wrapping in ("VecNorm", "both"):
        stock.append(VecNorm(in_keys=["observation"], new_api=True))
    return TransformedEnv(env, Compose(*stock), auto_unwrap=True) if stock else env


@torch.inference_mode()
def measure(batch: int, wrapping: str, steps: int, rounds: int) -> dict[str, float]:
    """Best seconds per step of each path; raises if the eager step is not ``env.step``'s."""
    g = torch.Generator().manual_seed(0)
    acts = [torch.rand(batch, 2, generator=g) * 0.4 - 0.2 for _ in range(steps)]
    envs = {name: make(batch, wrapping) for name in ("env.step", "eager", "compiled")}
    steppers = {"eager": TensorStep(envs["eager"]),
                "compiled": TensorStep(envs["compiled"], compile=True)}
    steppers["compiled"](steppers["compiled"].carry(envs["compiled"].reset()), acts[0])  # compile
    best: dict[str, float] = {}
    for _ in range(rounds):
        obs = {}
        for name, env in envs.items():
            env.set_seed(1)
            td = env.reset()
            step, carry = steppers.get(name), None
            if step is not None:
                carry = step.carry(td)
            t0 = time.perf_counter()
            for a in acts:
                if step is None:
                    td = env.step(td.set("action", a))["next"]
                else:
                    carry, out, _ = step(carry, a)
            best[name] = min(best.get(name, float("inf")), (time.perf_counter() - t0) / steps)
            obs[name] = td["observation"] if step is None else out["observation"]
        if not torch.equal(obs["env.step"], obs["eager"]):
            raise AssertionError(f"eager tensor step != env.step ({wrapping}, batch {batch})")
    return best


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[64, 4096])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    warnings.filterwarnings("ignore", message=".*VecNormV2.*")
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, steps {args.steps}, "
          f"rounds {args.rounds} (best of)")
    print(f"{'batch':>6s} {'wrapping':>16s} {'env.step us':>12s} {'eager us':>9s} "
          f"{'compiled us':>12s} {'env.step/eager':>15s} {'env.step/compiled':>18s}")
    rows = []
    for b in args.batches:
        for wrapping in WRAPPINGS:
            t = measure(b, wrapping, args.steps, args.rounds)
            e, s, c = t["env.step"], t["eager"], t["compiled"]
            rows.append({"batch": b, "wrapping": wrapping, **t})
            print(f"{b:6d} {wrapping:>16s} {e * 1e6:12.0f} {s * 1e6:9.0f} {c * 1e6:12.0f} "
                  f"{e / s:15.2f} {e / c:18.2f}")
    print("eager tensor step observations == env.step's (torch.equal) in every row")
    return rows


if __name__ == "__main__":
    main()
