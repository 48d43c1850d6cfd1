# ruff: noqa: E501  (one description per line reads best)
"""The configuration reference (``docs/configuration.md``), generated from the structured configs.

    python -m cascade_rl.config_reference > docs/configuration.md

Every leaf key of :class:`~cascade_rl.config.TrainConfig`, :class:`~cascade_rl.config.TransferConfig`,
:class:`~cascade_rl.config.SweepConfig` and :class:`~cascade_rl.config.CertifyConfig` needs an
entry in :data:`DESCRIPTIONS`; the test
``tests/test_config_reference.py`` fails when one is missing or the committed page is stale.
Defaults shown are the schemas' (the YAML files under ``conf/`` may choose other values: the
training defaults list picks ``env=quadrotor``, ``actor=gentle``, ``algo=default``,
``lagrangian=asymmetric``, ``curriculum=goal_anchor``, ``eval=default``, ``logger=wandb``,
``constraint=none``, ``inner_loop=pd``).
"""

from __future__ import annotations

import dataclasses
import sys

from cascade_rl.config import CertifyConfig, SweepConfig, TrainConfig, TransferConfig

__all__ = ["DESCRIPTIONS", "leaf_keys", "render"]

DESCRIPTIONS: dict[str, str] = {
    # env
    "env.name": "plant: `quadrotor` or `motor_cart` (docs/motor_cart.md)",
    "env.num_envs": "parallel envs in training (batch size)",
    "env.max_steps": "horizon T in steps (dt = 0.05 s)",
    "env.dF_max": "thrust-increment bound of the env, N (action `dF ∈ [-dF_max, dF_max]`)",
    "env.theta_max": "pitch-reference bound of the env, rad",
    "env.noise_std": "velocity noise std sigma_v, m/s per step, in both models (0: deterministic, L infinite)",
    "env.cost_margin": "training-only tightening of the safe set, m (cost `1{p_x > 9 - m}`); ignored by transfer/sweep",
    "env.force_max": "motor_cart: force-reference bound of the env, N (action `f* ∈ [-force_max, force_max]`)",
    "env.motor_time_constant": "motor_cart: motor lag tau of the full-order cart, s",
    # actor
    "actor.hidden": "hidden layer sizes of actor and critics",
    "actor.activation": "`tanh`, `relu` or `elu`",
    "actor.init_log_std": "initial exploration log-std (pre-tanh)",
    "actor.dF_bound": "the policy's own thrust bound, N (tanh-squashed, <= env.dF_max)",
    "actor.theta_bound": "the policy's own pitch-reference bound, rad (tanh-squashed, <= env.theta_max)",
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
    "algo.early_stop": "stop at the first iterate that meets the SPEC §4 'trained' criterion",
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
    "curriculum.anchor": "outer state to pull toward (inside the safe part of the goal ball); null: the plant's own (quadrotor `[8.925, 0, 9, 0]`, motor_cart `[0.8, 0]`)",
    "curriculum.start_weight": "initial pull weight in [0, 1]",
    "curriculum.decay_iterations": "iterations over which the weight decays linearly to 0",
    # logger
    "logger.backend": "`wandb` (offline by default), `csv`, `tensorboard` or `none`",
    "logger.project": "wandb project",
    "logger.mode": "wandb mode: `offline`, `online`, `disabled` (online if this or WANDB_MODE says so; `disabled` wins)",
    "logger.group": "wandb group (null: none)",
    # eval
    "eval.num_initial_states": "N, the fixed evaluation initial conditions (SPEC §6)",
    "eval.seed": "seed of the N initial conditions (the same set for every gain pair)",
    "eval.every": "evaluate the deterministic policy every this many iterations",
    "eval.goal_distance": "'ends near the goal': mean final distance bound, m",
    # inner loop
    "inner_loop.omega_n": "PD natural frequency, rad/s (K_p = J omega_n^2)",
    "inner_loop.zeta": "PD damping ratio (K_d = 2 J zeta omega_n)",
    "inner_loop.time_constant": "reference-rate filter time constant T_f, s",
    "inner_loop.reset_mode": "filter reset: `hold` (theta*_{-1} = theta*_0) or `zero`",
    "inner_loop.moment_max": "pitch-moment limit of the full plant, N·m",
    "inner_loop.k_p": "motor_cart: PI proportional gain (u = k_p e + k_i q, e = f* - f)",
    "inner_loop.k_i": "motor_cart: PI integral gain, 1/s",
    "inner_loop.command_max": "motor_cart: motor-command limit of the full plant, N",
    # constraint (reference-variation control, docs/certify.md)
    "constraint.kind": "reference-variation control: `none`, `lagrangian` (a second constraint D <= d_max, own multiplier) or `penalty` (fixed coeff)",
    "constraint.d_max": "bound D_max on E sum_t |theta*_t - theta*_{t-1}|, rad per episode (`lagrangian`)",
    "constraint.lambda_0": "initial multiplier lambda_2 of the D constraint",
    "constraint.lr": "dual-ascent step of lambda_2 (per rad of D - d_max)",
    "constraint.lr_up": "step of lambda_2 when D > d_max (null: lr)",
    "constraint.lambda_max": "upper clamp of lambda_2 (null: none)",
    "constraint.coeff": "fixed coefficient of the reference-variation term (`penalty`)",
    "constraint.measure": "D the multiplier sees: `deterministic` (the deterministic reference at the collected states) or `sampled` (the collected actions)",
    "constraint.penalize": "where the term acts: `policy` (actor loss, deterministic reference, differentiable) or `reward` (r - lambda_2 |dtheta*| of the sampled actions)",
    # safety (certified training, docs/certify.md)
    "safety.target_delta": "target full-order failure probability; set: train, certify, tighten lagrangian.delta, repeat (null: plain training; needs env.noise_std > 0)",
    "safety.rounds": "maximum rounds of certified training",
    "safety.round_iterations": "iterations budget of each round after the first (the first: algo.iterations)",
    "safety.omega_n": "omega_n values the certificate must hold at, rad/s (null: inner_loop.omega_n)",
    "safety.zeta": "zeta values the certificate must hold at (null: inner_loop.zeta)",
    "safety.route": "bound terms to invert: `analytic` (Lyapunov certificate) or `fitted` (empirical fit)",
    "safety.lyapunov_margin": "margin of the analytic Lyapunov certificate in certified training",
    # top level
    "seed": "seed of every random draw (iteration k uses (seed, k))",
    "device": "`cpu`, `cuda`, `cuda:N` or `mps`",
    "threads": "torch threads (1 is fastest for these small networks on 2 cores)",
    "checkpoint_every": "write `checkpoint.pt` every this many iterations (and at the end)",
    "resume": "continue from `checkpoint.pt` in the run dir",
    "checkpoint": "continue from this checkpoint file instead",
    "output": "file written in the run dir (policy, `transfer.json`, `sweep.json` or `certify.json`)",
    "progress": "show the progress bar",
    "policy": "path of a policy file written by `train`",
    "delta": "delta used in the bound (the larger of it and the measured reduced-model failure)",
    "lyapunov_margin": "margin of the analytic Lyapunov certificate (see `safety.analytic_alpha_beta`)",
    "omega_n": "the grid's omega_n values, rad/s (certify: null = the pair inner_loop.omega_n, inner_loop.zeta)",
    "zeta": "the grid's zeta values (certify: null = inner_loop.zeta)",
    "k_p": "motor_cart: the sweep's k_p values",
    "k_i": "motor_cart: the sweep's k_i values, 1/s",
    "report": "also write the report (tables and heatmaps) beside the sweep",
    "target_delta": "target full-order failure probability the certified delta_R is computed for",
    "table": "CSV table written in the run dir (`certify.csv`)",
}

SCHEMAS = {"train": TrainConfig, "transfer": TransferConfig, "sweep": SweepConfig,
           "certify": CertifyConfig}


def leaf_keys(schema: type) -> list[tuple[str, object]]:
    """``(dotted key, default)`` for every leaf of a config dataclass (groups are one level)."""
    out = []
    for f in dataclasses.fields(schema):
        default = (f.default_factory() if f.default_factory is not dataclasses.MISSING
                   else f.default)
        if dataclasses.is_dataclass(default):
            out += [(f"{f.name}.{g.name}", getattr(default, g.name))
                    for g in dataclasses.fields(default)]
        else:
            out.append((f.name, default))
    return out


def render() -> str:
    """The Markdown page: one table per entry point."""
    lines = ["# Configuration reference", "",
             "Generated by `python -m cascade_rl.config_reference` from the structured configs",
             "in `cascade_rl/config.py` (do not edit by hand). Defaults are the schemas'; the",
             "YAML files under `conf/` choose the group values (see each file). Invalid values",
             "stop every entry point at start-up with the key, the value and the allowed range.",
             ""]
    for name, schema in SCHEMAS.items():
        lines += [f"## `{name}` (`conf/{name}.yaml`)", "", "| key | default | meaning |",
                  "| --- | --- | --- |"]
        for key, default in leaf_keys(schema):
            lines.append(f"| `{key}` | `{default!r}` | {DESCRIPTIONS[key]} |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.stdout.write(render())
