# ruff: noqa: E501  (one description per line reads best)
"""The configuration reference (``docs/configuration.md``), generated from the schemas.

    python -m cascade_rl.config.reference > docs/configuration.md

Two parts: the command schemas (:class:`~cascade_rl.config.TrainConfig`,
:class:`~cascade_rl.config.TransferConfig`, :class:`~cascade_rl.config.SweepConfig`,
:class:`~cascade_rl.config.CertifyConfig`), and per built-in plant
(:data:`cascade_rl.plants.BUILTIN`) its ``env`` and ``inner_loop`` schemas
(:attr:`~cascade_rl.plants.CascadePlant.env_config`,
:attr:`~cascade_rl.plants.CascadePlant.inner_loop_config`) and its gain grid ``grid.<gain>``
(:attr:`~cascade_rl.plants.CascadePlant.gains`). Every command key needs an entry in
:data:`DESCRIPTIONS`, every plant key one in :data:`PLANT_DESCRIPTIONS` (the plant's own) or
:data:`COMMON_PLANT_DESCRIPTIONS` (keys of :class:`~cascade_rl.plants.EnvConfig` every plant
shares); ``tests/test_config_reference.py`` fails when one is missing or the committed page is
stale. Defaults shown are the schemas'; the plant tables also show what
``conf/env/<plant>.yaml`` sets.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from omegaconf import OmegaConf

from cascade_rl.config.schema import CertifyConfig, SweepConfig, TrainConfig, TransferConfig
from cascade_rl.plants import BUILTIN, CascadePlant, get_plant

__all__ = ["DESCRIPTIONS", "COMMON_PLANT_DESCRIPTIONS", "PLANT_DESCRIPTIONS", "SCHEMAS",
           "leaf_keys", "plant_keys", "describe", "render"]

#: The command keys (the plant's ``env``/``inner_loop``/``grid`` are one row each here).
DESCRIPTIONS: dict[str, str] = {
    # the plant's nodes (conf/env/<plant>.yaml; see "Plants")
    "env": "the plant and its task: `env=<plant>` picks `conf/env/<plant>.yaml`, which sets `env`, `inner_loop` and `grid`; keys per plant under [Plants](#plants)",
    "inner_loop": "the plant's inner loop (its two gains and limits); keys per plant under [Plants](#plants)",
    "grid": "the sweep's gain grid, gain name -> list of values (`grid.<gain>=[...]`); gains per plant under [Plants](#plants)",
    # actor
    "actor.hidden": "hidden layer sizes of actor and critics",
    "actor.activation": "`tanh`, `relu` or `elu`",
    "actor.init_log_std": "initial exploration log-std (pre-tanh)",
    "actor.output_low": "the policy's own bound of the low side per action entry (`-output_low[i] <= a_i <= output_bound[i]`); null: symmetric (`output_bound`)",
    "actor.output_bound": "the policy's own bound per entry of the reduced action (`abs(a_i) <= output_bound[i]`, tanh-squashed, tighter than the env's; one per action entry of the plant: quadrotor `[dF, theta*]`, motor_cart `[f*]`); null: the env's bounds",
    # algo
    "algo.name": "algorithm (`ppo_lagrangian`)",
    "algo.loss_mode": "`penalized_reward` (one critic on r - lambda c) or `cost_critic` (two critics)",
    "algo.iterations": "maximum training iterations (one episode per env each)",
    "algo.gamma": "discount (paper: 0.994)",
    "algo.lmbda": "GAE lambda",
    "algo.lr": "actor learning rate (paper: 4e-4)",
    "algo.critic_lr": "critic learning rate",
    "algo.clip_epsilon": "PPO clip range (paper: 0.05)",
    "algo.epochs": "PPO epochs per iteration",
    "algo.minibatch_size": "PPO minibatch size (frames)",
    "algo.entropy_coeff": "entropy bonus coefficient (0: no sampled entropy term)",
    "algo.critic_coeff": "critic loss coefficient",
    "algo.max_grad_norm": "gradient-norm clip, actor and critics separately",
    "algo.reward_scale": "rewards and costs are scaled by this before GAE (value-target normalisation)",
    "algo.normalize_advantage": "per-minibatch advantage normalisation",
    "algo.early_stop": "stop at the first iterate that meets the docs/spec.md §4 'trained' criterion",
    # lagrangian
    "lagrangian.mode": "`dual_ascent` or `pid`",
    "lagrangian.delta": "failure tolerance delta of the constraint (paper: 0.025)",
    "lagrangian.lambda_0": "initial multiplier (paper: 1)",
    "lagrangian.lr": "dual-ascent step eta (paper: 0.02)",
    "lagrangian.lr_up": "step when C > delta (asymmetric ascent; null: symmetric)",
    "lagrangian.lambda_max": "upper clamp of lambda (null: none)",
    "lagrangian.kp": "PID proportional gain",
    "lagrangian.ki": "PID integral gain",
    "lagrangian.kd": "PID derivative gain",
    "lagrangian.ema_alpha_p": "PID: EMA smoothing of the proportional error, [0, 1)",
    "lagrangian.ema_alpha_d": "PID: EMA smoothing of the cost for the derivative, [0, 1)",
    # curriculum
    "curriculum.enabled": "pull initial states toward `anchor` early in training",
    "curriculum.anchor": "outer state to pull toward (inside the safe part of the goal ball; one entry per outer-state entry); null: the plant's own (quadrotor `[8.925, 0, 9, 0]`, motor_cart `[0.8, 0]`)",
    "curriculum.start_weight": "initial pull weight in [0, 1]",
    "curriculum.decay_iterations": "iterations over which the weight decays linearly to 0",
    # exploration schedule (docs/transfer.md)
    "exploration.final_log_std": "the policy's log-std is capped, after each iteration, at a ceiling falling linearly from actor.init_log_std (at `start`) to this (at `end`); null: no cap",
    "exploration.start": "iteration at which the log-std ceiling starts to fall",
    "exploration.end": "iteration at which it reaches final_log_std (> start)",
    # shaping (training-only, docs/transfer.md)
    "shaping.lookahead": "s; the training cost also counts a step whose position this far ahead at the current velocity crosses the tightened wall (0: off; off for a plant that declares no wall)",
    "shaping.goal_coeff": "training reward -goal_coeff ||p - goal_target|| per step, linear in the distance (0: off; off for a plant that declares no goal entries)",
    "shaping.goal_target": "the position the goal shaping pulls toward (the plant's goal entries, quadrotor `[p_x, p_z]`); null: the curriculum anchor's",
    # logger
    "logger.backend": "`wandb` (offline by default), `csv`, `tensorboard` or `none`",
    "logger.project": "wandb project",
    "logger.mode": "wandb mode: `offline`, `online`, `disabled` (online if this or WANDB_MODE says so; `disabled` wins)",
    "logger.group": "wandb group (null: none)",
    # eval
    "eval.num_initial_states": "N, the fixed evaluation initial conditions (docs/spec.md §6)",
    "eval.seed": "seed of the N initial conditions (the same set for every gain pair)",
    "eval.every": "evaluate the deterministic policy every this many iterations",
    "eval.goal_distance": "'ends near the goal': mean final distance bound (the plant's outer-state units)",
    "eval.min_in_goal": "'trained' also needs this fraction of the evaluation episodes to end within goal_radius of the goal (0: not required; not for a plant that declares no goal entries)",
    "eval.goal_radius": "the goal ball's radius for min_in_goal (the task's bonus radius: 0.1)",
    # constraint (reference-variation control, docs/certify.md)
    "constraint.kind": "reference-variation control: `none`, `lagrangian` (a second constraint D <= d_max, own multiplier) or `penalty` (fixed coeff)",
    "constraint.d_max": "bound D_max on E sum_t |r_t - r_{t-1}| of the inner reference r (quadrotor: theta*, rad), per episode (`lagrangian`)",
    "constraint.lambda_0": "initial multiplier lambda_2 of the D constraint",
    "constraint.lr": "dual-ascent step of lambda_2 (per unit of D - d_max)",
    "constraint.lr_up": "step of lambda_2 when D > d_max (null: lr)",
    "constraint.lambda_max": "upper clamp of lambda_2 (null: none)",
    "constraint.coeff": "fixed coefficient of the reference-variation term (`penalty`)",
    "constraint.measure": "D the multiplier sees: `deterministic` (the deterministic reference at the collected states) or `sampled` (the collected actions)",
    "constraint.normalize": "step lambda_2 on the relative error (D - d_max) / d_max instead of D - d_max",
    "constraint.penalize": "where the term acts: `policy` (actor loss, deterministic reference, differentiable) or `reward` (r - lambda_2 |dr| of the sampled actions)",
    # safety (certified training, docs/certify.md)
    "safety.target_delta": "target full-order failure probability; set: train, certify, tighten lagrangian.delta, repeat (null: plain training; needs env.noise_std > 0)",
    "safety.rounds": "maximum rounds of certified training",
    "safety.round_iterations": "iterations budget of each round after the first (the first: algo.iterations)",
    "safety.gains": "gain pairs the certificate must hold at: a mapping gain name -> list of values, their product; a gain left out takes inner_loop's value (null: inner_loop's pair), e.g. `safety.gains='{zeta: [0.5, 0.7]}'`",
    "safety.route": "bound terms to invert: `analytic` (Lyapunov certificate) or `fitted` (empirical fit)",
    "safety.lyapunov_margin": "margin of the analytic Lyapunov certificate in certified training",
    # top level
    "seed": "seed of every random draw (iteration k uses (seed, k))",
    "device": "`cpu`, `cuda`, `cuda:N` or `mps`",
    "threads": "torch threads (1 is fastest for these small networks on 2 cores)",
    "compile": "compile the env step with `torch.compile(fullgraph=True)` (training's "
               "collection; every rollout of transfer/sweep/certify); equal to eager within "
               "float32 rounding, not bit for bit; a few seconds of compile per env shape, so it "
               "pays only for long runs (docs/performance.md)",
    "checkpoint_every": "write `checkpoint.pt` every this many iterations (and at the end)",
    "resume": "train: continue from `checkpoint.pt` in the run dir; sweep/certify: continue the certificate after the run dir's last finished round (`certificate_state.json`; a changed plan is refused)",
    "workers": "worker processes of the rollouts, one torch thread each (0: one per core); the results do not depend on it",
    "block_envs": "envs per block of the certificate's episodes (blocks cut across pairs; the counts do not depend on it)",
    "shard.index": "this job's shard of the grid's pairs (0-based), certified under the whole grid's plan",
    "shard.count": "shards the grid is split into (one job each, e.g. a Hydra multirun `shard.index=0,1 shard.count=2`; `report` joins them)",
    "resume_allow_changes": "let `resume=true` continue a checkpoint made with another config (seed, env, ...); otherwise that is refused, naming the changed keys",
    "checkpoint": "continue from this checkpoint file instead",
    "output": "file written in the run dir (policy, `transfer.json`, `sweep.json` or `certify.json`)",
    "progress": "show the progress bar",
    "policy": "path of a policy file written by `train`",
    "delta": "delta used in the bound (the larger of it and the measured reduced-model failure)",
    "lyapunov_margin": "margin of the analytic Lyapunov certificate (see `safety.lyapunov_certificate`)",
    "gains": "the gain pairs to certify: a mapping gain name -> list of values, their product; a gain left out takes inner_loop's value (null: inner_loop's pair), e.g. `'gains={omega_n: [2, 6], zeta: [0.2, 0.7]}'`",
    "confidence.level": "Monte-Carlo certificate: the stated confidence (family-wise over the pairs with region=joint) of the exact (Clopper-Pearson) one-sided upper bounds on the failure probability",
    "confidence.target_failure": "a pair is certified when its upper bound is <= this (with 0 failures: N >= ln(m / (1 - level)) / target_failure jointly, 756 for 99 pairs; ln(1 / (1 - level)) / target_failure per pair, 299)",
    "confidence.region": "`joint`: the certified set holds simultaneously over the pairs at `level` (Bonferroni, each pair at 1 - (1 - level)/m); `per_pair`: each pair on its own",
    "confidence.design": "`fixed`: certify from the eval.num_initial_states episodes; `adaptive`: rounds of fresh initial conditions, a pair stops once certified or refuted (error spending, docs/certify.md)",
    "confidence.rounds": "adaptive design: planned rounds R (looks per pair)",
    "confidence.first_round": "adaptive design: episodes per pair in the first round (the rounds grow geometrically to the N that certifies with 0 failures at the last look)",
    "confidence.final_share": "adaptive design: share of each pair's error spent at the last look (the rest split evenly over the earlier looks)",
    # what one run may cost (cascade_rl/config/limits.py), checked from the config before any work
    "limits.max_episodes": "the most episodes one run may make (every pair, adaptive round and the reduced model; training: its episodes and evaluations); a run whose config needs more is refused at start-up with the figure, e.g. `confidence.target_failure=1e-12` adaptive (7.6e14); raise it on purpose",
    "limits.max_env_steps": "the most env-steps one run may make (episodes x env.max_steps; training: algo.iterations x env.num_envs x env.max_steps and the evaluations); 1e10 is about 3.5 h of the sweep on the 2-core machine of docs/performance.md",
    "report": "also write the report (tables and heatmaps) beside the sweep",
    "target_delta": "target full-order failure probability the certified delta_R is computed for",
    "table": "CSV table written in the run dir (`certify.csv`)",
}

#: The keys of :class:`~cascade_rl.plants.EnvConfig` (every plant's ``env``), unless the plant
#: describes them itself in :data:`PLANT_DESCRIPTIONS`.
COMMON_PLANT_DESCRIPTIONS: dict[str, str] = {
    "env.plant": "the plant: a built-in short name (`quadrotor`, `motor_cart`) or the import path of a `CascadePlant` subclass (docs/new_plant.md); it chooses the schemas of `env` and `inner_loop`",
    "env.num_envs": "parallel envs in training (batch size)",
    "env.max_steps": "horizon T in steps (dt = 0.05 s)",
    "env.noise_std": "process-noise std on the outer velocity update, per step, in both models (0: deterministic, L infinite)",
    "env.cost_margin": "training-only tightening of the safe set; ignored by transfer/sweep/certify (the true cost)",
}

#: Each built-in plant's own keys: ``env.*``, ``inner_loop.*`` and ``grid.<gain>``.
PLANT_DESCRIPTIONS: dict[str, dict[str, str]] = {
    "quadrotor": {
        "env.noise_std": "velocity noise std sigma_v, m/s per step, in both models (0: deterministic, L infinite)",
        "env.cost_margin": "training-only tightening of the safe set, m (cost `1{p_x > 9 - m}`); ignored by transfer/sweep/certify",
        "env.dF_max": "thrust-increment bound of the env, N (action `dF ∈ [-dF_max, dF_max]`, < m g)",
        "env.theta_max": "pitch-reference bound of the env, rad (action `theta* ∈ [-theta_max, theta_max]`)",
        "inner_loop.omega_n": "PD natural frequency, rad/s (K_p = J omega_n^2)",
        "inner_loop.zeta": "PD damping ratio (K_d = 2 J zeta omega_n)",
        "inner_loop.time_constant": "reference-rate filter time constant T_f, s",
        "inner_loop.reset_mode": "filter reset: `hold` (theta*_{-1} = theta*_0) or `zero`",
        "inner_loop.moment_max": "pitch-moment limit of the full plant, N·m",
        "grid.omega_n": "the sweep's omega_n values, rad/s",
        "grid.zeta": "the sweep's zeta values",
    },
    "motor_cart": {
        "env.noise_std": "velocity noise std, m/s per step, in both models (0: deterministic, L infinite)",
        "env.cost_margin": "training-only tightening of the safe set, m (cost `1{x > 1 - m}`); ignored by transfer/sweep/certify",
        "env.force_max": "force-reference bound of the env, N (action `f* ∈ [-force_max, force_max]`)",
        "env.motor_time_constant": "motor lag tau of the full-order cart, s",
        "inner_loop.k_p": "PI proportional gain (u = k_p e + k_i q, e = f* - f)",
        "inner_loop.k_i": "PI integral gain, 1/s",
        "inner_loop.command_max": "motor-command limit of the full plant, N",
        "grid.k_p": "the sweep's k_p values",
        "grid.k_i": "the sweep's k_i values, 1/s",
    },
}

SCHEMAS = {"train": TrainConfig, "transfer": TransferConfig, "sweep": SweepConfig,
           "certify": CertifyConfig}

#: where ``conf/env/<plant>.yaml`` lives
CONF_ENV = Path(__file__).resolve().parents[2] / "conf" / "env"


def _default(f: dataclasses.Field):
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def leaf_keys(schema: type) -> list[tuple[str, object]]:
    """``(dotted key, default)`` for every leaf of a config dataclass (groups are one level).

    Examples:
        >>> dict(leaf_keys(SweepConfig))["eval.seed"]
        2024
    """
    out = []
    for f in dataclasses.fields(schema):
        default = _default(f)
        if dataclasses.is_dataclass(default):
            out += [(f"{f.name}.{g.name}", getattr(default, g.name))
                    for g in dataclasses.fields(default)]
        else:
            out.append((f.name, default))
    return out


def _yaml_values(plant: CascadePlant) -> dict:
    """What ``conf/env/<plant>.yaml`` sets, dotted key -> value (empty without the file)."""
    path = CONF_ENV / f"{plant.name}.yaml"
    if not path.is_file():
        return {}
    node = OmegaConf.to_container(OmegaConf.load(path))
    return {f"{group}.{k}": v for group in ("env", "inner_loop", "grid")
            for k, v in (node.get(group) or {}).items()}


def plant_keys(plant: CascadePlant) -> list[tuple[str, object, object]]:
    """``(dotted key, schema default, conf/env/<plant>.yaml value)`` of every ``env``,
    ``inner_loop`` and ``grid`` key of ``plant`` (a grid has no schema default: ``None``;
    a key the yaml leaves alone: ``None``).

    Examples:
        >>> [k for k, _, _ in plant_keys(get_plant("motor_cart")) if k.startswith("grid")]
        ['grid.k_p', 'grid.k_i']
    """
    yaml = _yaml_values(plant)
    out = []
    for group, schema in (("env", plant.env_config), ("inner_loop", plant.inner_loop_config)):
        for f in dataclasses.fields(schema):
            key = f"{group}.{f.name}"
            out.append((key, _default(f), yaml.get(key)))
    out += [(f"grid.{name}", None, yaml.get(f"grid.{name}")) for name in plant.gain_names]
    return out


def describe(key: str, plant: CascadePlant | None = None) -> str:
    """The description of a command key, or (with ``plant``) of one of the plant's keys; a gain
    (``inner_loop.<gain>``, ``grid.<gain>``) gets its allowed range appended.

    Raises:
        KeyError: the key is undocumented.
    """
    if plant is None:
        return DESCRIPTIONS[key]
    own = PLANT_DESCRIPTIONS.get(plant.name, {})
    text = own[key] if key in own else COMMON_PLANT_DESCRIPTIONS[key]
    group, _, name = key.partition(".")
    axis = next((a for a in plant.gains if a.name == name), None)
    if axis is not None and group in ("inner_loop", "grid"):
        each = "each value in" if group == "grid" else "in"
        text += f"; {each} {'(' if axis.low_open else '['}{axis.low:g}, {axis.high:g}]"
    return text


def _cell(value) -> str:
    return "" if value is None else f"`{value!r}`"


def render() -> str:
    """The Markdown page: one table per command, then one per built-in plant."""
    lines = ["# Configuration reference", "",
             "Generated by `python -m cascade_rl.config.reference` from the schemas: the",
             "commands' in `cascade_rl/config/` (`schema.py` re-exports them from their modules),",
             "each plant's `env` and `inner_loop` in `cascade_rl/plants/<plant>/config.py` and its",
             "gains (do not edit by hand).",
             "Defaults are the schemas'; the YAML files under `conf/` choose the group values",
             "(see each file). Invalid values and unknown keys (with or without Hydra's",
             "`+`, the nearest valid key suggested) stop every entry point at start-up with the key,",
             "the value and what is allowed.",
             "Every run's cost (episodes, env-steps) is computed from its config before any work",
             "and a run above `limits.max_episodes` or `limits.max_env_steps` is refused with the",
             "keys and the figure (`cascade_rl/config/limits.py`), as is a certificate statement",
             "float64 cannot hold (a per-pair error below 1e-15); raise a limit on purpose with",
             "`limits.max_episodes=...`.", ""]
    for name, schema in SCHEMAS.items():
        lines += [f"## `{name}` (`conf/{name}.yaml`)", "", "| key | default | meaning |",
                  "| --- | --- | --- |"]
        for key, default in leaf_keys(schema):
            lines.append(f"| `{key}` | `{default!r}` | {describe(key)} |")
        lines.append("")
    lines += ["## Plants", "",
              "`env=<plant>` picks `conf/env/<plant>.yaml` (a `_global_` package), which sets",
              "`env` (with `env.plant`), `inner_loop` and `grid`. `env.plant` chooses the schemas",
              "of `env` and `inner_loop`; `grid` (and `gains`, `safety.gains`) take the plant's",
              "gain names. `actor.output_bound` has one entry per entry of the plant's action.",
              ""]
    for short in BUILTIN:
        plant = get_plant(short)
        yaml = f"conf/env/{plant.name}.yaml"
        lines += [f"### `{plant.name}` (`env={plant.name}`, `{yaml}`)", "",
                  f"Schemas: `{plant.env_config.__name__}` (`env`), "
                  f"`{plant.inner_loop_config.__name__}` (`inner_loop`); gains "
                  + ", ".join(f"`{g}`" for g in plant.gain_names) + ".", "",
                  f"| key | default | `{yaml}` | meaning |", "| --- | --- | --- | --- |"]
        for key, default, value in plant_keys(plant):
            shown = "" if key.startswith("grid.") else f"`{default!r}`"
            lines.append(f"| `{key}` | {shown} | {_cell(value)} | {describe(key, plant)} |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    """``python -m cascade_rl.config.reference`` (``cascade-config-reference``): prints the
    reference."""
    sys.stdout.write(render())


if __name__ == "__main__":
    main()
