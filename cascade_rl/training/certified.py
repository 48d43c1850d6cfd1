"""Certified training: tighten the reduced-order constraint until Theorem 1 certifies a target.

``python -m cascade_rl.train safety.target_delta=0.9 env.noise_std=5 inner_loop.omega_n=6
inner_loop.zeta=0.7`` runs :func:`run_certified` instead of plain training. Each round:

1. train (PPO-Lagrangian on the reduced model with ``env.noise_std``, early stopping at the
   first iterate that meets the ``docs/spec.md`` §4 criterion with the round's
   ``lagrangian.delta``);
2. measure ``e0``, ``D`` (and the closed-loop failure) of the deterministic policy on the
   full-order closed loop at the gains (``safety.gains``, default the ``inner_loop`` pair)
   with :func:`cascade_rl.evaluation.gain_grid.evaluate_gain_grid`, and the certified
   ``delta_R = target_delta - L/(1-alpha)(e0 + beta D)`` of ``safety.route``
   (:func:`cascade_rl.safety.certify.certify_rows`; the smallest over the gains);
3. stop if the certificate holds (the measured reduced-model failure is ``<= delta_R``), or if
   no positive ``delta_R`` exists (the transfer term alone exceeds the target: no reduced-order
   tolerance can help; the message names the dominating term); otherwise set
   ``lagrangian.delta = delta_R`` when it is smaller, and continue training from the current
   weights for at most ``safety.round_iterations`` more iterations.

Every round is logged (``certify/*`` metrics at the trainer's iteration) and ``rounds.json``
is rewritten after each; every round's policy is kept as ``round_<k>/policy.pt``. Without
noise (``env.noise_std = 0``) ``L`` is infinite and no certificate can hold: the config check
refuses it before training starts (:func:`check_certifiable`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, replace
from pathlib import Path

import torch

from cascade_rl.config import NO_NOISE_CERTIFICATE, TrainConfig
from cascade_rl.config.checks import ConfigError
from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
from cascade_rl.evaluation.jobs import grid_pairs
from cascade_rl.evaluation.rollout import evaluation_initial_states
from cascade_rl.io import atomic_write_json
from cascade_rl.plants import get_plant
from cascade_rl.policy.file import load_eval_policy
from cascade_rl.safety.certify import certify_rows, l_unit, pair_message, summary_message
from cascade_rl.tracking import finish, log_metrics, make_logger

__all__ = ["NO_NOISE_MESSAGE", "check_certifiable", "certification_gains", "round_record",
           "run_certified"]

#: Why no round is run without noise.
NO_NOISE_MESSAGE = NO_NOISE_CERTIFICATE


def check_certifiable(cfg: TrainConfig) -> None:
    """Raises :class:`~cascade_rl.config.ConfigError` when ``safety.target_delta`` cannot be met
    by any round (no noise), before anything is trained."""
    if cfg.safety.target_delta is not None and not cfg.env.noise_std > 0:
        raise ConfigError(f"invalid config value safety.target_delta={cfg.safety.target_delta!r}"
                          f": {NO_NOISE_MESSAGE}")


def certification_gains(cfg: TrainConfig) -> dict[str, list[float]]:
    """The gain pairs the certificate must hold at, as paired lists: the product of
    ``safety.gains`` (a gain left out: ``inner_loop``'s value; null: the ``inner_loop`` pair).

    Examples:
        >>> from cascade_rl.config.settings import compose_settings
        >>> cfg = compose_settings("train", ["safety.gains={zeta: [0.5, 0.7]}"])
        >>> certification_gains(cfg)
        {'omega_n': [6.0, 6.0], 'zeta': [0.5, 0.7]}
    """
    plant = get_plant(cfg.env.plant)
    inner = plant.gain_values(cfg.inner_loop)
    grid = cfg.safety.gains or {k: [v] for k, v in inner.items()}
    return grid_pairs({k: grid.get(k, [inner[k]]) for k in plant.gain_names})


def _max(values):
    vals = [v for v in values if v is not None]
    return max(vals) if vals else None


def _min(values):
    vals = [v for v in values if v is not None]
    return min(vals) if vals else None


def round_record(k: int, delta: float, res: dict, route: str, trainer_info: dict) -> dict:
    """One entry of ``rounds.json`` from :func:`~cascade_rl.certify.certify_rows`' result."""
    pairs, summ = res["pairs"], res["summary"][route]
    bound_key = "bound" if route == "analytic" else "bound_fit"
    return {
        "round": k, **trainer_info, "delta": float(delta),
        "reduced_failure_probability": pairs[0].get("reduced_failure_probability"),
        "reduced_return": pairs[0].get("reduced_return"),
        "failure_probability_max": _max(p.get("failure_probability") for p in pairs),
        "D_max_over_gains": _max(p.get("D") for p in pairs),
        "e0": _max(p.get("e0") for p in pairs),
        "transfer_term_max": _max(p.get(f"{route}_transfer_term") for p in pairs),
        "bound_min": _min(p.get(bound_key) for p in pairs),
        "delta_R": summ["delta_R"], "feasible": summ["feasible"], "certified": summ["certified"],
        "worst": summ["worst"],
    }


def _log_round(logger, rec: dict, step: int) -> None:
    nums = {f"certify/{k}": float(v) for k, v in rec.items()
            if isinstance(v, (int, float)) and v is not None and math.isfinite(float(v))}
    log_metrics(logger, nums, step)


def run_certified(cfg: TrainConfig, run_dir: str | Path) -> dict:
    """Trains, certifies, tightens ``lagrangian.delta``, repeats (module docstring).

    Writes ``rounds.json`` (``{"target_delta", "route", "gains", "status", "message",
    "rounds": [...]}``; ``status`` is ``"certified"``, ``"impossible"`` or ``"round_limit"``),
    ``round_<k>/policy.pt``, and, as plain training does, ``checkpoint.pt``, ``cfg.output`` and
    ``metrics.json`` (the last round's policy).

    Raises:
        ConfigError: without noise (:func:`check_certifiable`).
    """
    from cascade_rl.training.trainer import PPOLagrangianTrainer

    check_certifiable(cfg)
    run_dir = Path(run_dir)
    s = cfg.safety
    plant = get_plant(cfg.env.plant)
    names = tuple(plant.gain_names)
    gains = certification_gains(cfg)
    n_pairs = len(gains[names[0]])
    torch.set_num_threads(cfg.threads)
    ics = evaluation_initial_states(plant, cfg.eval.num_initial_states, cfg.eval.seed)
    unit = l_unit(plant, cfg.env)
    logger = make_logger(cfg.logger, run_dir, "train", asdict(cfg))
    trainer = PPOLagrangianTrainer(cfg, run_dir, logger)
    delta = float(cfg.lagrangian.delta)
    doc = {"target_delta": float(s.target_delta), "route": s.route,
           "gains": [{k: gains[k][i] for k in names} for i in range(n_pairs)],
           "noise_std": float(cfg.env.noise_std),
           "status": "round_limit", "message": "", "rounds": []}
    print(f"certified training: target full-order failure <= {s.target_delta:g} at "
          f"{n_pairs} gain pair(s), noise_std {cfg.env.noise_std:g}, route {s.route}, "
          f"at most {s.rounds} rounds")
    try:
        for k in range(s.rounds):
            while not trainer.done():
                m = trainer.step()
                log_metrics(logger, {q: v for q, v in m.items() if q != "iteration"},
                            m["iteration"])
            path = run_dir / f"round_{k}" / "policy.pt"
            trainer.save_policy(path)
            rows = evaluate_gain_grid(
                load_eval_policy(path, cfg.device), gains, ics, env=cfg.env,
                inner_loop=cfg.inner_loop, delta=delta,
                lyapunov_margin=s.lyapunov_margin, seed=cfg.eval.seed, device=cfg.device,
                compile=cfg.compile,
            )
            res = certify_rows(rows, s.target_delta, l_unit=unit, gain_names=names)
            rec = round_record(k, delta, res, s.route, {
                "iteration": trainer.iteration, "frames": trainer.frames,
                "trained_at": trainer.trained_at, "policy": str(path)})
            rec["messages"] = [pair_message(p, s.target_delta, s.route, names)
                               for p in res["pairs"]]
            summ = res["summary"][s.route]
            doc["rounds"].append(rec)
            _log_round(logger, rec, trainer.iteration)
            print(f"round {k}: iteration {trainer.iteration}, lagrangian.delta {delta:.4g}, "
                  f"reduced failure {rec['reduced_failure_probability']}, D "
                  f"{rec['D_max_over_gains']}, transfer term {rec['transfer_term_max']}, "
                  f"delta_R {summ['delta_R']}")
            verdict = summary_message({s.route: summ}, s.target_delta, names)
            if summ["certified"]:
                doc.update(status="certified", message=verdict)
            elif not summ["feasible"]:
                doc.update(status="impossible", message=verdict + "; " + " | ".join(
                    m for m in rec["messages"] if "no positive" in m))
            else:
                doc["message"] = verdict
            atomic_write_json(doc, run_dir / "rounds.json")
            print(doc["message"])
            if doc["status"] != "round_limit" or k == s.rounds - 1:
                break
            if summ["delta_R"] < delta:  # tighten; else the policy missed its own delta: go on
                delta = float(summ["delta_R"])
            trainer.cfg = replace(
                trainer.cfg, lagrangian=replace(trainer.cfg.lagrangian, delta=delta),
                algo=replace(trainer.cfg.algo,
                             iterations=trainer.iteration + s.round_iterations))
            trainer.multiplier.delta[0] = delta
            trainer.trained_at = None
        trainer.save_checkpoint()
        trainer.save_policy(run_dir / cfg.output)
        atomic_write_json(trainer.history, run_dir / "metrics.json")
        atomic_write_json(doc, run_dir / "rounds.json")
    finally:
        trainer.shutdown()
        finish(logger)
    last = doc["rounds"][-1] if doc["rounds"] else {}
    summary = {"status": doc["status"], "rounds": len(doc["rounds"]),
               "iterations": trainer.iteration, "frames": trainer.frames,
               "delta": last.get("delta"), "delta_R": last.get("delta_R"),
               "policy": str(run_dir / cfg.output)}
    print("certified training summary:", summary)
    return summary
