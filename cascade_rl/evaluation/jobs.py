"""The evaluation jobs behind ``transfer``, ``sweep`` and ``certify``: compute, write the
result files atomically, return the document. Printing and tracking are the entry points'.

Each job takes validated settings (:func:`cascade_rl.config.settings.to_settings`), its run dir
and an already loaded, deterministic policy.
"""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import torch

from cascade_rl.config.schema import CertifyConfig, SweepConfig, TransferConfig
from cascade_rl.evaluation.adaptive import certify_adaptively
from cascade_rl.evaluation.certify_csv import format_certify_csv
from cascade_rl.evaluation.gain_grid import evaluate_gain_grid, run_settings, split_reduced
from cascade_rl.evaluation.rollout import evaluation_initial_states
from cascade_rl.io import atomic_write_json, atomic_write_text
from cascade_rl.plants import get_plant
from cascade_rl.safety.certify import (
    ROUTES,
    certify_rows,
    l_unit,
    pair_message,
    summary_message,
)
from cascade_rl.safety.confidence import CORRECTION, pair_level
from cascade_rl.safety.sequential import plan_rounds

__all__ = ["transfer", "sweep", "certify", "reduced_block", "grid_pairs",
           "certificate_settings", "certificate_kwargs"]


def grid_pairs(grid: dict[str, list[float]]) -> dict[str, list[float]]:
    """The product of a gain grid as paired lists (the first gain varies slowest).

    Examples:
        >>> grid_pairs({"omega_n": [2.0, 6.0], "zeta": [0.5, 0.7]})
        {'omega_n': [2.0, 2.0, 6.0, 6.0], 'zeta': [0.5, 0.7, 0.5, 0.7]}
    """
    names = list(grid)
    combos = list(itertools.product(*(grid[k] for k in names)))
    return {k: [c[i] for c in combos] for i, k in enumerate(names)}


def reduced_block(reduced: dict, delta: float) -> dict:
    """``sweep.json``'s ``"reduced"``: the reduced-model figures without the ``reduced_`` prefix,
    the configured ``delta`` and whether the reduced-order policy meets it."""
    out = {k.removeprefix("reduced_"): v for k, v in reduced.items()}
    out["delta"] = float(delta)
    p = out.get("failure_probability")
    out["meets_delta"] = p is not None and p <= delta
    return out


def certificate_kwargs(conf, num_pairs: int) -> dict:
    """:func:`~cascade_rl.evaluation.gain_grid.evaluate_gain_grid`'s certificate arguments for
    ``conf`` (a :class:`~cascade_rl.config.schema.ConfidenceConfig`) over ``num_pairs`` pairs:
    the level, the target and the per-pair level its region statement needs."""
    return {"confidence": conf.level, "target_failure": conf.target_failure,
            "certify_confidence": pair_level(conf.level, max(num_pairs, 1), conf.region)}


def _evaluate(cfg, policy, gains: dict[str, list[float]]) -> tuple[list[dict], dict, float]:
    torch.set_num_threads(cfg.threads)
    plant = get_plant(cfg.env.plant)
    ics = evaluation_initial_states(plant, cfg.eval.num_initial_states, cfg.eval.seed)
    conf = cfg.confidence
    num_pairs = len(next(iter(gains.values()))) if gains else 0
    t0 = time.perf_counter()
    rows = evaluate_gain_grid(
        policy, gains, ics, env=cfg.env, inner_loop=cfg.inner_loop, delta=cfg.delta,
        lyapunov_margin=cfg.lyapunov_margin, seed=cfg.eval.seed, device=cfg.device,
        compile=cfg.compile, **certificate_kwargs(conf, num_pairs),
    )
    wall = time.perf_counter() - t0
    settings = run_settings(
        cfg.policy, env=cfg.env, inner_loop=cfg.inner_loop,
        num_initial_states=cfg.eval.num_initial_states, seed=cfg.eval.seed, delta=cfg.delta,
        lyapunov_margin=cfg.lyapunov_margin, device=cfg.device, threads=cfg.threads,
    )
    settings.update(certificate_settings(conf, max(num_pairs, 1)))
    if conf.design == "adaptive" and rows:
        rows, settings["certificate"] = _adaptive(cfg, policy, gains, rows)
        wall = time.perf_counter() - t0
    return rows, settings, wall


def certificate_settings(conf, num_pairs: int) -> dict:
    """The ``settings`` entries that say which statement the certificate makes:
    ``confidence_level`` (the stated level), ``target_failure``, ``region`` (``joint``:
    simultaneously over the pairs; ``per_pair``), ``correction`` (``"Bonferroni"`` or
    ``None``), ``pair_confidence_level`` (each pair's bound) and ``design``.

    Examples:
        >>> from cascade_rl.config.schema import ConfidenceConfig
        >>> s = certificate_settings(ConfidenceConfig(), 99)
        >>> s["region"], s["correction"], round(s["pair_confidence_level"], 6)
        ('joint', 'Bonferroni', 0.999495)
    """
    joint = conf.region == "joint"
    return {"confidence_level": float(conf.level), "target_failure": float(conf.target_failure),
            "region": conf.region, "correction": CORRECTION if joint else None,
            "family_size": int(num_pairs),
            "pair_confidence_level": pair_level(conf.level, num_pairs, conf.region),
            "design": conf.design}


def _adaptive(cfg, policy, gains: dict[str, list[float]], rows: list[dict]):
    """The certificate columns of ``rows`` from the adaptive rounds
    (:func:`~cascade_rl.evaluation.adaptive.certify_adaptively`) and its summary."""
    conf = cfg.confidence
    plan = plan_rounds(conf.target_failure, conf.level, len(rows), region=conf.region,
                       rounds=conf.rounds, first=conf.first_round, final_share=conf.final_share)
    res = certify_adaptively(policy, gains, plan, env=cfg.env, inner_loop=cfg.inner_loop,
                             seed=cfg.eval.seed, device=cfg.device, compile=cfg.compile,
                             log=print)
    out = []
    for row, pair in zip(rows, res["pairs"]):
        out.append({**row, "failure_count": pair["failure_count"],
                    "failure_upper": pair["failure_upper"],
                    "certified": pair["decision"] == "certified",
                    "refuted": pair["decision"] == "refuted",
                    "certificate_episodes": pair["episodes"]})
    summary = {"sizes": list(plan.sizes), "alphas": list(plan.alphas),
               "rounds": res["rounds"], "episodes": res["episodes"],
               "wall_time_s": res["wall_time_s"],
               "decided_round": [p["decided_round"] for p in res["pairs"]]}
    return out, summary


def transfer(cfg: TransferConfig, run_dir: str | Path, policy) -> dict:
    """One gain pair (``cfg.inner_loop``'s): writes ``cfg.output`` (relative to ``run_dir``).

    Returns:
        ``{"settings", "result"}`` (the result keyed as
        :func:`~cascade_rl.evaluation.grid_rows.pair_keys`).
    """
    gains = {k: [v] for k, v in get_plant(cfg.env.plant).gain_values(cfg.inner_loop).items()}
    (pair,), settings, wall = _evaluate(cfg, policy, gains)
    settings["wall_time_s"] = round(wall, 4)
    doc = {"settings": settings, "result": pair}
    atomic_write_json(doc, Path(run_dir) / cfg.output)
    return doc


def sweep(cfg: SweepConfig, run_dir: str | Path, policy) -> dict:
    """The whole grid ``cfg.grid`` × N initial conditions as one batch: writes ``cfg.output``.

    Returns:
        ``{"settings", "reduced", "grid"}`` (``docs/sweep.md``).
    """
    rows, settings, wall = _evaluate(cfg, policy, grid_pairs(cfg.grid))
    rows, reduced = split_reduced(rows)
    settings.update({**{k: [float(v) for v in vals] for k, vals in cfg.grid.items()},
                     "num_pairs": len(rows), "wall_time_s": round(wall, 4)})
    doc = {"settings": settings, "reduced": reduced_block(reduced, cfg.delta), "grid": rows}
    atomic_write_json(doc, Path(run_dir) / cfg.output)
    return doc


def certify(cfg: CertifyConfig, run_dir: str | Path, policy) -> dict:
    """The Theorem-1 terms and ``delta_R`` at ``cfg.gains`` (null: the inner loop's pair);
    writes ``cfg.output`` and ``cfg.table``.

    Returns:
        ``{"settings", "target_delta", "reduced", "pairs", "summary", "messages"}``.
    """
    plant = get_plant(cfg.env.plant)
    names = tuple(plant.gain_names)
    grid = cfg.gains or {k: [v] for k, v in plant.gain_values(cfg.inner_loop).items()}
    pairs = grid_pairs(grid)
    rows, settings, wall = _evaluate(cfg, policy, pairs)
    res = certify_rows(rows, cfg.target_delta, l_unit=l_unit(plant, cfg.env), gain_names=names)
    messages = [pair_message(p, cfg.target_delta, r, names) for p in res["pairs"] for r in ROUTES]
    messages.append(summary_message(res["summary"], cfg.target_delta, names))
    settings.update({**{k: sorted(set(v)) for k, v in pairs.items()},
                     "num_pairs": len(rows), "wall_time_s": round(wall, 4)})
    reduced = {k: rows[0].get(k) for k in ("reduced_failure_probability", "reduced_return",
                                           "reduced_final_distance")} if rows else {}
    doc = {"settings": settings, "target_delta": float(cfg.target_delta), "reduced": reduced,
           "pairs": res["pairs"], "summary": res["summary"], "messages": messages}
    run_dir = Path(run_dir)
    atomic_write_json(doc, run_dir / cfg.output)
    atomic_write_text(format_certify_csv(res["pairs"], names), run_dir / cfg.table)
    return doc
