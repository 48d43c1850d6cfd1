"""PPO-Lagrangian training on the reduced-order model: the loop ``cascade_rl.train`` runs.

The trainer's parts are built by :mod:`cascade_rl.training.building` (env, networks'
spec, multiplier, collector); the reference-variation constraint is
:mod:`cascade_rl.training.reference_constraint`.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict
from pathlib import Path

import torch
from tensordict import TensorDictBase

from cascade_rl.config import TrainConfig
from cascade_rl.config.checks import ConfigError
from cascade_rl.evaluation.rollout import (
    episode_figures,
    evaluation_initial_states,
    is_trained,
    rollout_records,
)
from cascade_rl.io import atomic_save
from cascade_rl.objectives.lagrangian import LagrangeMultiplier
from cascade_rl.objectives.ppo_lagrangian import PPOLagrangianLoss
from cascade_rl.plants import get_plant
from cascade_rl.policy.file import save_policy
from cascade_rl.policy.network import GaussianHead, make_actor, make_critic
from cascade_rl.tracking import flatten_config
from cascade_rl.training.building import (
    actor_spec,
    make_collector,
    make_reduced_env,
    make_training_env,
    multiplier_kwargs,
)
from cascade_rl.training.checkpoint import load_resume_state
from cascade_rl.training.reference_constraint import ReferenceConstraint

__all__ = ["PPOLagrangianTrainer", "discounted_cost_estimate", "config_changes"]

#: Config keys a resumed run may change (they do not change what is trained).
RESUMABLE_KEYS = ("resume", "resume_allow_changes", "checkpoint", "progress", "checkpoint_every",
                  "output", "threads", "device", "algo.iterations", "eval.every", "logger.")


def config_changes(stored: dict, current: dict) -> dict:
    """Keys (dotted) whose value differs between a checkpoint's config and this run's, less
    :data:`RESUMABLE_KEYS`: ``{key: (stored, current)}``.

    Examples:
        >>> config_changes({"seed": 0, "algo": {"iterations": 5}},
        ...                {"seed": 1, "algo": {"iterations": 9}})
        {'seed': (0, 1)}
    """
    a, b = flatten_config(stored), flatten_config(current)
    # a key newer than the checkpoint is no change while this run keeps its default
    defaults = flatten_config(asdict(TrainConfig()))
    a.update({k: defaults[k] for k in set(b) - set(a) if k in defaults})
    keys = sorted(set(a) | set(b))
    return {k: (a.get(k), b.get(k)) for k in keys
            if a.get(k) != b.get(k) and not any(k == r or (r.endswith(".") and k.startswith(r))
                                                 for r in RESUMABLE_KEYS)}


def discounted_cost_estimate(cost: torch.Tensor, gamma: float) -> torch.Tensor:
    """The paper's ``C = mean over episodes of (1/T) sum_t gamma^t c_t``.

    Args:
        cost (Tensor): ``[N, T]`` per-step costs of N whole episodes.
        gamma (float): discount.

    Examples:
        >>> discounted_cost_estimate(torch.ones(2, 4), 1.0)
        tensor(1.)
    """
    t = cost.shape[-1]
    weights = gamma ** torch.arange(t, dtype=cost.dtype, device=cost.device)
    return (cost * weights).sum(-1).mean() / t


def check_resume_config(state: dict, cfg: TrainConfig, path, *, allow_changes: bool) -> dict:
    """The :func:`config_changes` of a checkpoint ``state`` (from
    :func:`~cascade_rl.training.checkpoint.load_resume_state`) against ``cfg``.

    Raises:
        ConfigError: a change that alters the run, listing the keys, unless ``allow_changes``.
    """
    diff = config_changes(state.get("config") or {}, asdict(cfg))
    if diff and not allow_changes:
        shown = "; ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in list(diff.items())[:8])
        raise ConfigError(f"invalid config value resume=true: the checkpoint {path} was made "
                          f"with another config ({shown}); resume with the same config, or "
                          "set resume_allow_changes=true if that is intended")
    return diff


class PPOLagrangianTrainer(ReferenceConstraint):
    """Owns the env, models, loss, optimisers and multiplier of one training run.

    Built from the config by :mod:`~cascade_rl.training.building`'s functions; the
    reference-variation control (``cfg.constraint``) is
    :class:`~cascade_rl.training.reference_constraint.ReferenceConstraint`'s.

    Each iteration collects exactly one episode per env (``frames_per_batch = num_envs * T``,
    envs reset at each batch), so the multiplier's cost estimate is over whole episodes. Every
    random draw of iteration ``k`` comes from generators seeded with ``(seed, k)``: a resumed run
    repeats an uninterrupted one exactly.

    Args:
        cfg (TrainConfig): the validated config.
        run_dir (Path): where checkpoints and the policy go.
        logger: a TorchRL logger or ``None``.
    """

    def __init__(self, cfg: TrainConfig, run_dir: str | Path, logger=None):
        self.cfg, self.run_dir, self.logger = cfg, Path(run_dir), logger
        torch.manual_seed(cfg.seed)
        e, p, a = cfg.env, cfg.actor, cfg.algo
        self.plant = plant = get_plant(e.plant)
        self.env, self.curriculum = make_training_env(cfg, plant)
        self.eval_env = make_reduced_env(cfg, cfg.eval.num_initial_states, cost_margin=0.0,
                                         seed=cfg.seed)
        self.eval_states = evaluation_initial_states(plant, cfg.eval.num_initial_states,
                                                     cfg.eval.seed)
        self.actor_spec = actor_spec(cfg)
        self.actor = make_actor(**self.actor_spec).to(cfg.device)
        ckw = plant.network_kwargs()
        self.critic = make_critic(hidden=p.hidden, activation=p.activation, **ckw).to(cfg.device)
        self.cost_critic = None
        if a.loss_mode == "cost_critic":
            self.cost_critic = make_critic(hidden=p.hidden, activation=p.activation,
                                           out_key="cost_value", **ckw).to(cfg.device)
        self.multiplier = LagrangeMultiplier(**multiplier_kwargs(cfg))
        self.loss = PPOLagrangianLoss(
            self.actor, self.critic, self.multiplier, cost_critic=self.cost_critic,
            mode=a.loss_mode, gamma=a.gamma, lmbda=a.lmbda, clip_epsilon=a.clip_epsilon,
            entropy_coeff=a.entropy_coeff, critic_coeff=a.critic_coeff,
            reward_scale=a.reward_scale, normalize_advantage=a.normalize_advantage,
        )
        critics = [self.critic] + ([self.cost_critic] if self.cost_critic is not None else [])
        self.critic_params = [q for c in critics for q in c.parameters()]
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=a.lr, foreach=True)
        self.critic_opt = torch.optim.Adam(self.critic_params, lr=a.critic_lr, foreach=True)
        self.iteration, self.frames, self.history = 0, 0, []
        self.trained_at: int | None = None
        self.frames_per_batch = e.num_envs * e.max_steps
        self.collector = make_collector(cfg, self.env, self.actor, self.frames_per_batch)
        self._iterator = None

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict:
        return {
            "iteration": self.iteration, "frames": self.frames, "history": self.history,
            "trained_at": self.trained_at,
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "cost_critic": None if self.cost_critic is None else self.cost_critic.state_dict(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "multiplier": self.multiplier.state_dict(), "config": asdict(self.cfg),
        }

    def load_state_dict(self, state: dict) -> None:
        self.iteration, self.frames = state["iteration"], state["frames"]
        self.history, self.trained_at = list(state["history"]), state["trained_at"]
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        if self.cost_critic is not None:
            self.cost_critic.load_state_dict(state["cost_critic"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.multiplier.load_state_dict(state["multiplier"])

    def save_checkpoint(self, path: Path | None = None) -> Path:
        path = path or self.run_dir / "checkpoint.pt"
        atomic_save(self.state_dict(), path)
        return path

    def resume(self, path: str | Path, *, allow_changes: bool = False) -> None:
        """Loads a checkpoint of this run.

        Raises:
            ValueError: ``path`` is not a training checkpoint (e.g. a policy file).
            ConfigError: its stored config differs from this run's in a key that changes the
                run (seed, plant, env, networks, algorithm...), listing the keys, unless
                ``allow_changes``.
            ValueError: with ``allow_changes``, a checkpoint whose networks or optimiser state
                do not fit this run's (e.g. another ``actor.hidden``).
        """
        state = load_resume_state(path)
        diff = check_resume_config(state, self.cfg, path, allow_changes=allow_changes)
        try:
            self.load_state_dict(state)
        except (RuntimeError, KeyError, ValueError, TypeError) as err:  # e.g. another network
            first = (str(err).strip().splitlines() or [type(err).__name__])[0]
            changed = f" (changed: {', '.join(diff)})" if diff else ""
            raise ValueError(f"checkpoint {path} does not fit this run{changed}: {first}; even "
                             "with resume_allow_changes=true the networks, plant and sizes must "
                             "match") from err

    def save_policy(self, path: Path) -> None:
        """The policy file, a function of the run's config and seed alone: the last
        evaluation's metrics without its wall-clock ones (``time/*``), so two identical runs
        write the same bytes (the same ``policy_sha256`` in every sweep of it)."""
        last = next((h for h in reversed(self.history) if "eval/p_fail" in h), None)
        if last is not None:
            last = {k: v for k, v in last.items() if not k.startswith("time/")}
        save_policy(self.actor, path, spec=self.actor_spec, meta={
            "iteration": self.iteration, "frames": self.frames, "trained_at": self.trained_at,
            "lambda": self.multiplier.lambda_.tolist(), "config": asdict(self.cfg),
            "last_eval": last,
        })

    # ------------------------------------------------------------------------- loop
    def _seed_iteration(self, k: int) -> None:
        seed = (self.cfg.seed * 1_000_003 + k) % (2**62)
        torch.manual_seed(seed)
        self.env.set_seed(seed)

    def _curriculum_weight(self, k: int) -> float:
        c = self.cfg.curriculum
        if not c.enabled:
            return 0.0
        return max(0.0, c.start_weight * (1.0 - k / c.decay_iterations))

    def _update(self, batch: TensorDictBase) -> dict:
        a = self.cfg.algo
        self.loss.compute_advantage(batch)
        smooth_coeff = self._smoothness_coeff()
        # the minibatches carry what the loss reads: the advantages are computed, so neither the
        # "next" entries nor the env's state and cost bookkeeping are gathered again and again
        flat = batch.exclude("next", "outer_state", "episode_cost", "cost",
                             "collector").reshape(-1)
        n = flat.shape[0]
        mb = min(a.minibatch_size, n)
        sums: dict[str, float] = {}
        count = 0
        for _ in range(a.epochs):
            perm = torch.randperm(n, device=flat.device)
            for start in range(0, n - mb + 1, mb):
                minibatch = flat[perm[start:start + mb]]
                out = self.loss(minibatch)
                actor_loss = out["loss_objective"] + out.get("loss_entropy", 0.0)
                if smooth_coeff is not None:  # reference variation, penalised on the policy
                    smooth = self._reference_smoothness(minibatch)
                    actor_loss = actor_loss + smooth_coeff * smooth
                    out.set("loss_reference_smoothness", smooth.detach())
                critic_loss = out["loss_critic"] + out.get("loss_cost_critic", 0.0)
                self.actor_opt.zero_grad(set_to_none=True)
                self.critic_opt.zero_grad(set_to_none=True)
                (actor_loss + critic_loss).backward()
                torch.nn.utils.clip_grad_norm_(self.actor.parameters(), a.max_grad_norm)
                torch.nn.utils.clip_grad_norm_(self.critic_params, a.max_grad_norm)
                self.actor_opt.step()
                self.critic_opt.step()
                for k, v in out.items():
                    sums[k] = sums.get(k, 0.0) + float(v.detach().mean())
                count += 1
        return {f"train/{k}": v / max(count, 1) for k, v in sums.items()}

    def evaluate(self) -> dict:
        """Deterministic policy on the reduced model over the fixed evaluation set."""
        m = episode_figures(rollout_records(self.eval_env, self.actor, self.eval_states,
                                            plant=self.plant), self.plant)
        ev = self.cfg.eval
        in_goal = (m["final_distance"] < ev.goal_radius).float().mean().item()
        return {
            "eval/p_fail": m["failed"].float().mean().item(),
            "eval/return": m["return"].mean().item(),
            "eval/final_distance": m["final_distance"].mean().item(),
            "eval/in_goal": in_goal,
            "eval/reference_variation": m["reference_variation"].mean().item(),
            "eval/trained": float(
                is_trained(m, self.cfg.lagrangian.delta, ev.goal_distance)
                # no in-goal part for a plant that declares no goal entries
                and (in_goal >= ev.min_in_goal or self.plant.task.goal_index is None) and (
                    # a reference-variation constraint is part of "trained" (docs/certify.md)
                    self.cfg.constraint.kind != "lagrangian"
                    or m["reference_variation"].mean().item() <= self.cfg.constraint.d_max)),
        }

    def _log_std(self) -> torch.Tensor:
        return self._head().log_std.detach()

    def _head(self) -> GaussianHead:
        return next(m for m in self.actor.modules() if isinstance(m, GaussianHead))

    def _cap_log_std(self, k: int) -> None:
        """The exploration schedule (``cfg.exploration``): after iteration ``k``'s update the
        log-std is capped at the schedule's ceiling."""
        ceiling = self.cfg.exploration.ceiling(k, self.cfg.actor.init_log_std)
        if ceiling is not None:
            with torch.no_grad():
                self._head().log_std.clamp_(max=ceiling)

    def step(self) -> dict:
        """One iteration: collect, update the policy, update the multiplier; returns metrics."""
        k = self.iteration
        t0 = time.perf_counter()
        self._seed_iteration(k)
        self.curriculum.weight = self._curriculum_weight(k)
        if self._iterator is None:
            self._iterator = iter(self.collector)
        batch = next(self._iterator)
        t_collect = time.perf_counter() - t0
        cost = batch.get(("next", "cost"))[..., 0]
        episode_cost = batch.get(("next", "episode_cost"))[..., -1, 0]  # CostSum at the last step
        c_est = discounted_cost_estimate(cost, self.cfg.algo.gamma).item()
        lam = self.multiplier.lambda_[0].item()
        metrics = {
            "iteration": k, "frames": self.frames + batch.numel(),
            "train/episode_return": batch.get(("next", "reward"))[..., 0].sum(-1).mean().item(),
            "train/episode_cost": episode_cost.mean().item(),
            "train/violation_rate": (episode_cost > 0).float().mean().item(),
            "train/discounted_cost": c_est, "train/lambda": lam,
            "train/curriculum_weight": self.curriculum.weight,
        }
        metrics.update(self._reference_costs(batch, cost))
        d_est = metrics.pop("_reference_estimate", None)
        metrics.update(self._update(batch))
        self._cap_log_std(k)
        metrics["train/policy_log_std"] = self._log_std().mean().item()
        self.multiplier.update(c_est if d_est is None else torch.tensor([c_est, d_est]))
        self.frames += batch.numel()
        self.iteration += 1
        dt = time.perf_counter() - t0
        metrics["time/fps"] = batch.numel() / dt
        metrics["time/collect_fraction"] = t_collect / dt
        if self.iteration % self.cfg.eval.every == 0 or self.iteration == self.cfg.algo.iterations:
            metrics.update(self.evaluate())
            # the first trained iterate once the curriculum has released (early stopping never
            # cuts the curriculum short), or the last one if the run ends before it releases
            if metrics["eval/trained"] and self.trained_at is None and (
                self._curriculum_weight(self.iteration) == 0.0
                or self.iteration >= self.cfg.algo.iterations
            ):
                self.trained_at = self.iteration
        if any(not math.isfinite(v) for v in metrics.values() if isinstance(v, float)):
            raise FloatingPointError(f"non-finite training metrics at iteration {k}: {metrics}")
        self.history.append(metrics)
        return metrics

    def done(self) -> bool:
        a = self.cfg.algo
        return self.iteration >= a.iterations or (a.early_stop and self.trained_at is not None)

    def shutdown(self) -> None:
        self.collector.shutdown()
