"""PPO-Lagrangian training on the reduced-order model: the loop ``cascade_rl.train`` runs."""

from __future__ import annotations

import math
import time
from dataclasses import asdict
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import Compose, EnvBase, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cascade_rl.config.checks import ConfigError
from cascade_rl.config.schema import TrainConfig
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
from cascade_rl.tracking import flatten_config
from cascade_rl.training.checkpoint import load_checkpoint, save_policy
from cascade_rl.training.collect import episode_collector
from cascade_rl.training.models import GaussianHead, make_actor, make_critic
from cascade_rl.transforms import CostSum, GoalShaping, InitialStateCurriculum, LookaheadCost

__all__ = ["PPOLagrangianTrainer", "discounted_cost_estimate", "make_reduced_env",
           "multiplier_kwargs", "reference_increments", "actor_spec", "config_changes"]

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


def make_reduced_env(cfg: TrainConfig, num_envs: int, *, cost_margin: float,
                     seed: int) -> EnvBase:
    """The reduced env of ``cfg.env`` (plant ``cfg.env.plant``) with ``num_envs`` rows."""
    return get_plant(cfg.env.plant).make_reduced_env(cfg.env, num_envs, cost_margin=cost_margin,
                                                     seed=seed, device=cfg.device)


def shaping_transforms(cfg: TrainConfig, plant, anchor: list[float]) -> list:
    """The training env's task shaping (``cfg.shaping``): a :class:`LookaheadCost` and/or a
    :class:`GoalShaping` (none when both are off). What the plant does not declare is off: no
    ``wall``, no look-ahead cost; no ``goal_index``, no goal pull.

    Raises:
        ConfigError: a ``goal_target`` of the wrong length.
    """
    s, out = cfg.shaping, []
    if s.lookahead > 0 and plant.wall is not None:
        pos, vel, x_max = plant.wall
        out.append(LookaheadCost(pos, vel, x_max, horizon=s.lookahead,
                                 margin=cfg.env.cost_margin))
    if s.goal_coeff > 0 and plant.goal_index is not None:
        index = list(plant.goal_index)
        target = ([anchor[i] for i in index] if s.goal_target is None
                  else list(s.goal_target))
        if len(target) != len(index):
            raise ConfigError(f"invalid config value shaping.goal_target={s.goal_target!r}: "
                              f"allowed {len(index)} finite numbers (the goal entries {index} of "
                              f"{plant.name}'s outer state) or null")
        out.append(GoalShaping(index, target, coeff=s.goal_coeff))
    return out


def actor_spec(cfg: TrainConfig) -> dict:
    """:func:`~cascade_rl.training.models.make_actor` keyword arguments (saved with the policy):
    the env's action bounds, tightened by ``actor.output_bound``, the networks' sizes and the
    plant's observation scaling.

    Raises:
        ConfigError: ``actor.output_bound`` does not have one entry per action entry.
    """
    plant = get_plant(cfg.env.plant)
    low, high = plant.policy_bounds(cfg.env, cfg.actor.output_bound, cfg.actor.output_low)
    return {"action_low": low, "action_high": high, "hidden": list(cfg.actor.hidden),
            "activation": cfg.actor.activation, "init_log_std": cfg.actor.init_log_std,
            **plant.network_kwargs()}


def multiplier_kwargs(cfg: TrainConfig) -> dict:
    """:class:`LagrangeMultiplier` arguments: ``cfg.lagrangian``'s, plus with
    ``constraint.kind="lagrangian"`` a second constraint ``D <= constraint.d_max`` (dual ascent
    with the constraint's own steps; in PID mode ``ki = constraint.lr``, ``kp = kd = 0``, which
    is dual ascent with that step).

    Examples:
        >>> cfg = TrainConfig()
        >>> cfg.constraint.kind, cfg.constraint.d_max = "lagrangian", 0.05
        >>> kw = multiplier_kwargs(cfg)
        >>> kw["delta"], kw["lambda_0"], kw["lr"]
        ([0.025, 0.05], [1.0, 0.0], [0.02, 0.05])
    """
    lg, con = cfg.lagrangian, cfg.constraint
    kw = {"delta": lg.delta, "lambda_0": lg.lambda_0, "mode": lg.mode, "lr": lg.lr,
          "lr_up": lg.lr_up, "lambda_max": lg.lambda_max, "kp": lg.kp, "ki": lg.ki, "kd": lg.kd,
          "ema_alpha_p": lg.ema_alpha_p, "ema_alpha_d": lg.ema_alpha_d}
    if con.kind != "lagrangian":
        return kw
    pair = {"delta": con.d_max, "lambda_0": con.lambda_0, "lr": con.lr, "kp": 0.0,
            "ki": con.lr, "kd": 0.0, "ema_alpha_p": 0.0, "ema_alpha_d": 0.0}
    out = {k: [kw[k], v] for k, v in pair.items()}
    out["mode"] = lg.mode
    out["lr_up"] = [lg.lr if lg.lr_up is None else lg.lr_up,
                    con.lr if con.lr_up is None else con.lr_up]
    out["normalize"] = [False, bool(con.normalize)]
    out["lambda_max"] = None if lg.lambda_max is None and con.lambda_max is None else [
        math.inf if v is None else v for v in (lg.lambda_max, con.lambda_max)]
    return out


def reference_increments(reference: torch.Tensor,
                         traj_ids: torch.Tensor | None = None) -> torch.Tensor:
    """Per-step reference variation ``|r_t - r_{t-1}|`` along the last dim ``[..., T]``.

    0 at ``t = 0`` and wherever ``traj_ids`` changes (a new episode starts), so that the sum over
    an episode is its ``sum_{t>=1} |r_t - r_{t-1}|`` (Theorem 1's ``D`` before the expectation).

    Examples:
        >>> reference_increments(torch.tensor([[0.0, 0.1, -0.1, -0.1]]))
        tensor([[0.0000, 0.1000, 0.2000, 0.0000]])
        >>> reference_increments(torch.tensor([0.0, 0.1, 0.5]), torch.tensor([0, 0, 1]))
        tensor([0.0000, 0.1000, 0.0000])
    """
    inc = torch.zeros_like(reference)
    inc[..., 1:] = (reference[..., 1:] - reference[..., :-1]).abs()
    if traj_ids is not None:
        new = traj_ids[..., 1:] != traj_ids[..., :-1]
        inc[..., 1:] = torch.where(new, torch.zeros_like(inc[..., 1:]), inc[..., 1:])
    return inc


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


class PPOLagrangianTrainer:
    """Owns the env, models, loss, optimisers and multiplier of one training run.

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
        anchor = cfg.curriculum.anchor
        anchor = list(plant.curriculum_anchor) if anchor is None else list(anchor)
        if len(anchor) != plant.obs_dim:
            raise ConfigError(
                f"invalid config value curriculum.anchor={anchor!r}: allowed {plant.obs_dim} "
                f"finite numbers (the outer state of {plant.name}) or null"
            )
        base = make_reduced_env(cfg, e.num_envs, cost_margin=e.cost_margin, seed=cfg.seed)
        self.curriculum = InitialStateCurriculum(anchor, weight=0.0)
        # the per-episode cost sum ("episode_cost") is what the cost metrics read
        self.env: EnvBase = TransformedEnv(base, Compose(
            self.curriculum, *shaping_transforms(cfg, plant, anchor), CostSum()))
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
        # the same batches as TorchRL's Collector, bit for bit, without its per-step overhead
        # (training/collect.py); the Collector where the env or the actor is not supported
        self.collector = episode_collector(self.env, self.actor, compile=cfg.compile)
        if self.collector is None:
            self.collector = Collector(
                self.env, self.actor, frames_per_batch=self.frames_per_batch, total_frames=-1,
                reset_at_each_iter=True, device=cfg.device,
                auto_register_policy_transforms=False,
            )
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
        state = load_checkpoint(path)
        missing = [k for k in ("iteration", "actor", "actor_opt", "multiplier", "history")
                   if not isinstance(state, dict) or k not in state]
        if missing:
            what = ("a policy file" if isinstance(state, dict) and "spec" in state
                    else "not a training checkpoint")
            raise ValueError(f"checkpoint {path} is {what} (no {missing}): give the run's "
                             "checkpoint.pt")
        diff = config_changes(state.get("config") or {}, asdict(self.cfg))
        if diff and not allow_changes:
            shown = "; ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in list(diff.items())[:8])
            raise ConfigError(f"invalid config value resume=true: the checkpoint {path} was made "
                              f"with another config ({shown}); resume with the same config, or "
                              "set resume_allow_changes=true if that is intended")
        try:
            self.load_state_dict(state)
        except (RuntimeError, KeyError, ValueError, TypeError) as err:  # e.g. another network
            first = (str(err).strip().splitlines() or [type(err).__name__])[0]
            changed = f" (changed: {', '.join(diff)})" if diff else ""
            raise ValueError(f"checkpoint {path} does not fit this run{changed}: {first}; even "
                             "with resume_allow_changes=true the networks, plant and sizes must "
                             "match") from err

    def save_policy(self, path: Path) -> None:
        save_policy(self.actor, path, spec=self.actor_spec, meta={
            "iteration": self.iteration, "frames": self.frames, "trained_at": self.trained_at,
            "lambda": self.multiplier.lambda_.tolist(), "config": asdict(self.cfg),
            "last_eval": next((h for h in reversed(self.history) if "eval/p_fail" in h), None),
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
                and (in_goal >= ev.min_in_goal or self.plant.goal_index is None) and (
                    # a reference-variation constraint is part of "trained" (docs/certify.md)
                    self.cfg.constraint.kind != "lagrangian"
                    or m["reference_variation"].mean().item() <= self.cfg.constraint.d_max)),
        }

    def _reference_costs(self, batch: TensorDictBase, cost: torch.Tensor) -> dict:
        """Reference-variation control (``cfg.constraint``), before the update.

        Writes the per-step ``|r_t - r_{t-1}|`` of the collected (sampled) inner references
        into ``batch`` for the loss: with the fixed coefficient as ``("next", "reward_penalty")``
        (``kind="penalty"``), or beside the cost as ``("next", "constraint_costs")`` ``[..., 2]``
        (``kind="lagrangian"``). Returns metrics; ``"_reference_estimate"`` is the ``D`` the
        second multiplier is updated with (``constraint.measure``).
        """
        con = self.cfg.constraint
        if con.kind == "none":
            return {}
        idx, bounds = self.plant.reference_index, self.plant.reference_bounds(self.cfg.env)
        traj = batch.get(("collector", "traj_ids"), None)
        inc = reference_increments(batch.get("action")[..., idx].clamp(*bounds), traj)
        out = {"train/reference_variation": inc.sum(-1).mean().item()}
        if con.penalize == "policy":  # the previous state of every step, itself at a reset
            obs = batch.get("observation")
            prev = torch.cat([obs[..., :1, :], obs[..., :-1, :]], dim=-2)
            if traj is not None:
                new = torch.ones_like(traj, dtype=torch.bool)
                new[..., 1:] = traj[..., 1:] != traj[..., :-1]
                prev = torch.where(new[..., None], obs, prev)
            batch.set("prev_observation", prev)
            inc_reward = torch.zeros_like(inc)
        else:
            inc_reward = inc
        if con.kind == "penalty":
            if con.penalize == "reward":
                batch.set(("next", "reward_penalty"), (con.coeff * inc).unsqueeze(-1))
            return out
        batch.set(("next", "constraint_costs"), torch.stack([cost, inc_reward], -1))
        estimate = out["train/reference_variation"]
        if con.measure == "deterministic":
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                det = self.actor(batch.select("observation").clone()).get("action")[..., idx]
            estimate = reference_increments(det.clamp(*bounds), traj).sum(-1).mean().item()
            out["train/reference_variation_deterministic"] = estimate
        out["train/lambda_reference"] = self.multiplier.lambda_[1].item()
        out["_reference_estimate"] = estimate
        return out

    def _smoothness_coeff(self) -> float | None:
        """The coefficient of the policy-side reference-variation term (``None``: not used)."""
        con = self.cfg.constraint
        if con.kind == "none" or con.penalize != "policy":
            return None
        return con.coeff if con.kind == "penalty" else self.multiplier.lambda_[1].item()

    def _reference_smoothness(self, minibatch: TensorDictBase) -> torch.Tensor:
        """``T * mean |r(s_t) - r(s_{t-1})|`` of the *deterministic* inner reference over
        the minibatch's steps (differentiable; a per-episode D), ``constraint.penalize=policy``.
        """
        idx = self.plant.reference_index
        obs = torch.cat([minibatch.get("observation"), minibatch.get("prev_observation")])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            ref = self.actor(TensorDict({"observation": obs}, obs.shape[:-1])).get("action")
        cur, prev = ref[..., idx].chunk(2)
        return (cur - prev).abs().mean() * self.cfg.env.max_steps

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
            if metrics["eval/trained"] and self.trained_at is None and (
                self._curriculum_weight(self.iteration) == 0.0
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
