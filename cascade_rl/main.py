"""``make run``: the main job end to end (for now a closed-loop rollout demo)."""

from __future__ import annotations

import torch

from cascade_rl.envs import ReducedQuadrotorEnv, make_closed_loop_env


def main() -> None:
    torch.manual_seed(0)
    omega_n = torch.tensor([2.0, 4.0, 8.0, 12.0])
    env = make_closed_loop_env(4, omega_n=omega_n, zeta=0.5, seed=0)
    reduced = ReducedQuadrotorEnv(batch_size=[4], seed=0)
    td = env.rollout(200, break_when_any_done=False)
    red = reduced.rollout(200, break_when_any_done=False)
    print("closed-loop rollout, random policy, 4 envs x 200 steps")
    for i, wn in enumerate(omega_n.tolist()):
        err = td["next", "tracking_error"][i].mean().item()
        print(f"  omega_n={wn:5.1f} zeta=0.5  mean |theta - theta*| = {err:.4f} rad, "
              f"steps with cost = {int(td['next', 'cost'][i].sum())}")
    print(f"reduced model: mean reward {red['next', 'reward'].mean().item():.3f}")


if __name__ == "__main__":
    main()
