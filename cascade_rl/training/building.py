"""Building a training run's parts from its config: the reduced env with the curriculum, the
task shaping and the cost sum; the actor's spec; the multiplier's arguments; the collector."""

from __future__ import annotations

import math

from torchrl.collectors import Collector
from torchrl.envs import Compose, EnvBase, TransformedEnv

from cascade_rl.config import TrainConfig
from cascade_rl.config.checks import ConfigError
from cascade_rl.plants import get_plant
from cascade_rl.plants.mismatch import param_sampler
from cascade_rl.training.collect import episode_collector
from cascade_rl.transforms import CostSum, GoalShaping, InitialStateCurriculum, LookaheadCost

__all__ = ["make_reduced_env", "shaping_transforms", "make_training_env", "actor_spec",
           "multiplier_kwargs", "make_collector"]


def make_reduced_env(cfg: TrainConfig, num_envs: int, *, cost_margin: float,
                     seed: int, randomised: bool = False) -> EnvBase:
    """The reduced env of ``cfg.env`` (plant ``cfg.env.plant``) with ``num_envs`` rows; with
    ``randomised``, its parameters drawn per episode at reset from
    ``cfg.domain_randomisation`` (:func:`~cascade_rl.plants.mismatch.param_sampler`; none
    drawn: the nominal model)."""
    plant = get_plant(cfg.env.plant)
    sampler = (param_sampler(plant, cfg.env, cfg.domain_randomisation) if randomised
               else None)
    kwargs = {} if sampler is None else {"param_sampler": sampler}
    return plant.make_reduced_env(cfg.env, num_envs, cost_margin=cost_margin, seed=seed,
                                  device=cfg.device, **kwargs)


def shaping_transforms(cfg: TrainConfig, plant, anchor: list[float]) -> list:
    """The training env's task shaping (``cfg.shaping``): a :class:`LookaheadCost` and/or a
    :class:`GoalShaping` (none when both are off). What the plant does not declare is off: no
    ``wall``, no look-ahead cost; no ``goal_index``, no goal pull.

    Raises:
        ConfigError: a ``goal_target`` of the wrong length.
    """
    s, out = cfg.shaping, []
    if s.lookahead > 0 and plant.task.wall is not None:
        pos, vel, x_max = plant.task.wall
        out.append(LookaheadCost(pos, vel, x_max, horizon=s.lookahead,
                                 margin=cfg.env.cost_margin))
    if s.goal_coeff > 0 and plant.task.goal_index is not None:
        index = list(plant.task.goal_index)
        target = ([anchor[i] for i in index] if s.goal_target is None
                  else list(s.goal_target))
        if len(target) != len(index):
            raise ConfigError(f"invalid config value shaping.goal_target={s.goal_target!r}: "
                              f"allowed {len(index)} finite numbers (the goal entries {index} of "
                              f"{plant.name}'s outer state) or null")
        out.append(GoalShaping(index, target, coeff=s.goal_coeff))
    return out


def actor_spec(cfg: TrainConfig) -> dict:
    """:func:`~cascade_rl.policy.network.make_actor` keyword arguments (saved with the policy):
    the env's action bounds, tightened by ``actor.output_bound``, the networks' sizes and the
    plant's observation scaling.

    Raises:
        ConfigError: ``actor.output_bound`` does not have one entry per action entry.
    """
    plant = get_plant(cfg.env.plant)
    low, high = plant.policy_bounds(cfg.env, cfg.actor.output_bound, cfg.actor.output_low,
                                    plant_bound=cfg.actor.plant_bound)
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


def make_training_env(cfg: TrainConfig, plant) -> tuple[EnvBase, InitialStateCurriculum]:
    """The training env of ``cfg`` and its curriculum (weight 0 until the trainer sets it):
    ``cfg.env.num_envs`` reduced envs in the curriculum, the task shaping and ``CostSum``.

    Raises:
        ConfigError: a ``curriculum.anchor`` of the wrong length, or bad shaping
            (:func:`shaping_transforms`).
    """
    e = cfg.env
    anchor = cfg.curriculum.anchor
    anchor = list(plant.task.anchor) if anchor is None else list(anchor)
    if len(anchor) != plant.physics.outer_dim:
        raise ConfigError(
            f"invalid config value curriculum.anchor={anchor!r}: allowed {plant.physics.outer_dim} "
            f"finite numbers (the outer state of {plant.name}) or null"
        )
    base = make_reduced_env(cfg, e.num_envs, cost_margin=e.cost_margin, seed=cfg.seed,
                            randomised=True)
    curriculum = InitialStateCurriculum(anchor, weight=0.0)
    # the per-episode cost sum ("episode_cost") is what the cost metrics read
    env = TransformedEnv(base, Compose(curriculum, *shaping_transforms(cfg, plant, anchor),
                                       CostSum()))
    return env, curriculum


def make_collector(cfg: TrainConfig, env: EnvBase, actor, frames_per_batch: int):
    """The training collector: one whole episode per env per batch.

    The same batches as TorchRL's ``Collector``, bit for bit, without its per-step overhead
    (:class:`~cascade_rl.training.collect.EpisodeCollector`); the ``Collector`` where the env
    or the actor is not supported.
    """
    collector = episode_collector(env, actor, compile=cfg.compile)
    if collector is None:
        collector = Collector(
            env, actor, frames_per_batch=frames_per_batch, total_frames=-1,
            reset_at_each_iter=True, device=cfg.device,
            auto_register_policy_transforms=False,
        )
    return collector
