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

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cascade_rl.config.settings import compose_settings
from cascade_rl.evaluation.jobs import grid_pairs
from cascade_rl.evaluation.rollout import evaluation_initial_states
from cascade_rl.plants import get_plant
from cascade_rl.policy.file import load_policy


@torch.inference_mode()
def rollout_from(env, policy, outer_states):
    """The whole deterministic rollout from given outer states (every key kept)."""
    td = env.reset(TensorDict({"outer_state": outer_states}, env.batch_size))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return env.rollout(env.base_env.max_steps if hasattr(env, "base_env") else env.max_steps,
                           policy, tensordict=td, auto_reset=False, break_when_any_done=False)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy")
    ap.add_argument("--out", default="position_gap.csv")
    args = ap.parse_args()
    torch.set_num_threads(1)
    plant = get_plant("motor_cart")
    cfg = compose_settings("sweep", ["env=motor_cart", "env.max_steps=100"])
    env, inner = cfg.env, cfg.inner_loop
    policy = load_policy(args.policy)
    ics = evaluation_initial_states(plant, 100, 2024)
    reduced = rollout_from(plant.make_reduced_env(env, 100, cost_margin=0.0, seed=2024), policy,
                           ics)
    x_red = reduced["next", "outer_state"][..., 0]
    paired = grid_pairs(cfg.grid)
    pairs = list(zip(paired["k_p"], paired["k_i"]))
    gains = {k: torch.tensor(v)[:, None].expand(len(pairs), 100) for k, v in paired.items()}
    closed = plant.closed_loop_env(env, inner, (len(pairs), 100), gains, seed=2024)
    ro = rollout_from(closed, policy, ics.expand(len(pairs), 100, 2))
    x = ro["next", "outer_state"][..., 0]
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
