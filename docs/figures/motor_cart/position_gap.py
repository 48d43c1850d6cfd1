"""How far the full-order cart strays from the reduced one, per gain pair (docs/motor_cart.md).

    python docs/figures/motor_cart/position_gap.py POLICY [--out position_gap.csv]

Runs the deterministic policy from the 100 evaluation initial conditions on the reduced cart and
on the closed loop at every pair of the default grid (``SweepConfig().k_p`` x ``k_i``), and
writes per pair: ``gap`` = mean over episodes of ``max_t |x_full,t - x_reduced,t|`` (m),
``x_max`` = mean over episodes of ``max_t x_full,t`` (m), ``tracking_error`` (mean ``|f - f*|``,
N), ``signed_error`` (mean over episodes of ``|mean_t (f - f*)|``, N) and ``failure_probability``.
"""

from __future__ import annotations

import argparse
import csv
import itertools

import torch

from cascade_rl.training.checkpoint import load_policy
from cascade_rl.config import EnvConfig, InnerLoopConfig, SweepConfig
from cascade_rl.plants import get_plant
from cascade_rl.evaluation.rollout import evaluation_initial_states, rollout_from


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy")
    ap.add_argument("--out", default="position_gap.csv")
    args = ap.parse_args()
    torch.set_num_threads(1)
    plant = get_plant("motor_cart")
    env, inner = EnvConfig(name="motor_cart", max_steps=100), InnerLoopConfig()
    policy = load_policy(args.policy)
    ics = evaluation_initial_states(100, 2024, plant="motor_cart")
    reduced = rollout_from(plant.make_reduced_env(env, 100, cost_margin=0.0, seed=2024), policy,
                           ics)
    x_red = reduced["next", "observation"][..., 0]
    grid = SweepConfig()
    pairs = list(itertools.product(grid.k_p, grid.k_i))
    kp = torch.tensor([p[0] for p in pairs])[:, None].expand(len(pairs), 100)
    ki = torch.tensor([p[1] for p in pairs])[:, None].expand(len(pairs), 100)
    closed = plant.make_closed_loop_env((len(pairs), 100), kp, ki, env=env, inner_loop=inner,
                                        seed=2024)
    ro = rollout_from(closed, policy, ics.expand(len(pairs), 100, 2))
    x = ro["next", "observation"][..., 0]
    err = ro["inner_state"][..., 0] - ro["action"][..., 0].clamp(-env.force_max, env.force_max)
    with open(args.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["k_p", "k_i", "gap", "x_max", "tracking_error", "signed_error",
                    "failure_probability"])
        for g, (a, b) in enumerate(pairs):
            w.writerow([a, b, round((x[g] - x_red).abs().amax(-1).mean().item(), 4),
                        round(x[g].amax(-1).mean().item(), 4),
                        round(err[g].abs().mean().item(), 4),
                        round(err[g].mean(-1).abs().mean().item(), 4),
                        (x[g] > 1.0).any(-1).float().mean().item()])
    print(f"reduced cart: mean max x {x_red.amax(-1).mean().item():.3f} m, "
          f"max {x_red.amax().item():.3f} m; wrote {args.out}")


if __name__ == "__main__":
    main()
