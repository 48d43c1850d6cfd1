"""Training frames/s: the TorchRL pipeline (``PPOLagrangianTrainer``) vs a minimal pure-torch PPO.

Both run in this process on the same reduced quadrotor physics, with the same network sizes,
envs, horizon, epochs and minibatch size. The pure-torch loop calls the physics functions
directly and writes PPO-clip, GAE and the tanh-Gaussian log-prob by hand (CleanRL style).

    python benchmarks/train_throughput.py [--iterations 6] [--threads 1]
"""

from __future__ import annotations

import argparse
import copy
import math
import tempfile
import time

import torch
from torch import nn
from torchrl.collectors import Collector
from torchrl.modules import TanhNormal
from torchrl.objectives import ClipPPOLoss

from cascade_rl.config import TrainConfig
from cascade_rl.config.settings import compose_settings
from cascade_rl.plants.quadrotor import physics as quad
from cascade_rl.training.building import actor_spec
from cascade_rl.training.collect import episode_collector
from cascade_rl.training.trainer import PPOLagrangianTrainer


def torchrl_fps(cfg: TrainConfig, iterations: int, torchrl_collector: bool = False,
                previous_loss: bool = False) -> float:
    with tempfile.TemporaryDirectory() as d:
        trainer = PPOLagrangianTrainer(cfg, d)
        if torchrl_collector:  # the previous collection path (same batches, bit for bit)
            trainer.collector = Collector(
                trainer.env, trainer.actor, frames_per_batch=trainer.frames_per_batch,
                total_frames=-1, reset_at_each_iter=True, auto_register_policy_transforms=False)
        if previous_loss:  # TorchRL's TanhNormal and a functional ClipPPOLoss (same values)
            trainer.actor.module[1].distribution_class = TanhNormal
            a = cfg.algo
            trainer.loss.ppo = ClipPPOLoss(
                trainer.actor, trainer.critic, clip_epsilon=a.clip_epsilon, entropy_bonus=False,
                critic_coeff=a.critic_coeff, loss_critic_type="l2",
                normalize_advantage=a.normalize_advantage)
            trainer.collector = episode_collector(trainer.env, trainer.actor)
        trainer.step()  # warm-up
        t0 = time.perf_counter()
        for _ in range(iterations):
            trainer.step()
        dt = time.perf_counter() - t0
        trainer.shutdown()
    return iterations * cfg.env.num_envs * cfg.env.max_steps / dt


def mlp(i, o, h):
    return nn.Sequential(nn.Linear(i, h[0]), nn.Tanh(), nn.Linear(h[0], h[1]), nn.Tanh(),
                         nn.Linear(h[1], o))


def pure_torch_fps(cfg: TrainConfig, iterations: int) -> float:
    e, a = cfg.env, cfg.algo
    n, t_max = e.num_envs, e.max_steps
    params, task = quad.QuadrotorParams(), quad.QuadrotorTask()
    high = torch.tensor(actor_spec(cfg)["action_high"])
    actor, critic = mlp(4, 2, cfg.actor.hidden), mlp(4, 1, cfg.actor.hidden)
    log_std = nn.Parameter(torch.full((2,), cfg.actor.init_log_std))
    opt_a = torch.optim.Adam([*actor.parameters(), log_std], lr=a.lr)
    opt_c = torch.optim.Adam(critic.parameters(), lr=a.critic_lr)
    loc_s, scale_s = torch.tensor([5.0, 0, 5, 0]), torch.tensor([4.0, 1.5, 4, 1.5])
    gen = torch.Generator().manual_seed(0)
    lam = 1.0

    def logp(mu, u):  # tanh-squashed Gaussian, action = high * tanh(u)
        std = log_std.exp()
        lp = (-0.5 * ((u - mu) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        return lp - (2 * (math.log(2) - u - nn.functional.softplus(-2 * u))).sum(-1)

    def iteration():
        nonlocal lam
        obs = quad.sample_initial_state((n,), gen)
        obs_b, u_b, lp_b, r_b, c_b = [], [], [], [], []
        with torch.no_grad():
            for _ in range(t_max):
                x = (obs - loc_s) / scale_s
                mu = actor(x)
                u = mu + log_std.exp() * torch.randn(mu.shape, generator=gen)
                act = high * torch.tanh(u)
                nxt = quad.outer_step(obs, params.hover_thrust + act[:, :1], act[:, 1:], params)
                obs_b.append(x), u_b.append(u), lp_b.append(logp(mu, u))
                r_b.append(quad.reward(nxt, task)[:, 0]), c_b.append(quad.cost(nxt, task)[:, 0])
                obs = nxt
            x_all = torch.stack(obs_b)
            values = critic(x_all)[..., 0]
            last_v = critic((obs - loc_s) / scale_s)[:, 0]
            rew = a.reward_scale * (torch.stack(r_b) - lam * torch.stack(c_b))
            adv = torch.zeros_like(rew)
            gae = torch.zeros(n)
            for t in reversed(range(t_max)):
                nv = last_v if t == t_max - 1 else values[t + 1]
                delta = rew[t] + a.gamma * nv - values[t]
                gae = delta + a.gamma * a.lmbda * gae
                adv[t] = gae
            target = adv + values
        flat = [z.reshape(n * t_max, *z.shape[2:]) for z in
                (x_all, torch.stack(u_b), torch.stack(lp_b), adv, target)]
        mb = min(a.minibatch_size, n * t_max)
        for _ in range(a.epochs):
            perm = torch.randperm(n * t_max, generator=gen)
            for s in range(0, n * t_max - mb + 1, mb):
                idx = perm[s:s + mb]
                x, u, lp0, ad, tg = (z[idx] for z in flat)
                ad = (ad - ad.mean()) / (ad.std() + 1e-8)
                ratio = (logp(actor(x), u) - lp0).exp()
                pl = -torch.min(ratio * ad, ratio.clamp(1 - a.clip_epsilon,
                                                        1 + a.clip_epsilon) * ad).mean()
                vl = a.critic_coeff * (critic(x)[:, 0] - tg).pow(2).mean()
                opt_a.zero_grad(), opt_c.zero_grad()
                (pl + vl).backward()
                nn.utils.clip_grad_norm_([*actor.parameters(), log_std], a.max_grad_norm)
                nn.utils.clip_grad_norm_(critic.parameters(), a.max_grad_norm)
                opt_a.step(), opt_c.step()
        lam = max(0.0, lam + 0.02 * ((torch.stack(c_b).sum(0) / t_max).mean().item() - 0.025))

    iteration()  # warm-up
    t0 = time.perf_counter()
    for _ in range(iterations):
        iteration()
    return iterations * n * t_max / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=1, help="interleaved rounds (best of)")
    ap.add_argument("--compile", action="store_true", help="also time compile=true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = compose_settings("train", ["logger=none", "progress=false"])
    cfg.eval.every = 10**9  # time training only
    cfg.curriculum.enabled = False
    cfg.algo.iterations = 10**9
    cases = {"pure-torch PPO (baseline)": lambda: pure_torch_fps(cfg, args.iterations),
             "cascade_rl (EpisodeCollector)": lambda: torchrl_fps(cfg, args.iterations),
             "cascade_rl, TanhNormal + functional loss": lambda: torchrl_fps(
                 cfg, args.iterations, previous_loss=True),
             "cascade_rl, TorchRL Collector": lambda: torchrl_fps(cfg, args.iterations, True)}
    if args.compile:
        compiled = copy.deepcopy(cfg)
        compiled.compile = True
        cases["cascade_rl, compile=true"] = lambda: torchrl_fps(compiled, args.iterations)
    best: dict[str, float] = {}
    for _ in range(args.rounds):  # interleaved, so the machine's load weighs on each alike
        for name, run in cases.items():
            best[name] = max(best.get(name, 0.0), run())
    base = best["pure-torch PPO (baseline)"]
    print(f"torch threads: {torch.get_num_threads()}; {cfg.env.num_envs} envs x "
          f"{cfg.env.max_steps} steps, {cfg.algo.epochs} epochs, minibatch "
          f"{cfg.algo.minibatch_size}, {args.iterations} iterations each, best of "
          f"{args.rounds} interleaved round(s)")
    print(f"{'pipeline':32s} {'frames/s':>10s} {'ratio':>7s}")
    for name, fps in best.items():
        print(f"{name:32s} {fps:10.0f} {fps / base:7.2f}")


if __name__ == "__main__":
    main()
