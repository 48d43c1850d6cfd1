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

from cascade_rl.config import CertifyConfig, SweepConfig, TransferConfig
from cascade_rl.evaluation.certification import (
    RoundState,
    certify_pairs,
    make_plan,
    round_generator,
    shard_pairs,
)
from cascade_rl.evaluation.certify_csv import format_certify_csv
from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
from cascade_rl.evaluation.grid_output import run_settings, split_reduced
from cascade_rl.evaluation.parallel import WorkerPool
from cascade_rl.evaluation.rollout import evaluation_initial_states
from cascade_rl.io import atomic_write_json, atomic_write_text
from cascade_rl.plants import get_plant
from cascade_rl.plants.mismatch import draw_deployment, refuse_bounds, resolve_mismatch
from cascade_rl.safety.certify import (
    ROUTES,
    certify_rows,
    l_unit,
    pair_message,
    summary_message,
)
from cascade_rl.safety.confidence import CORRECTION, pair_level

__all__ = ["transfer", "sweep", "certify", "reduced_block", "grid_pairs", "grid_of",
           "certificate_settings", "certificate_kwargs", "plan_key", "round_state", "preflight",
           "STATE_FILE"]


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
    ``conf`` (a :class:`~cascade_rl.config.ConfidenceConfig`) over ``num_pairs`` pairs:
    the level, the target and the per-pair level its region statement needs."""
    return {"confidence": conf.level, "target_failure": conf.target_failure,
            "certify_confidence": pair_level(conf.level, max(num_pairs, 1), conf.region)}


def _evaluate(cfg, policy, gains: dict[str, list[float]],
              run_dir: str | Path | None = None) -> tuple[list[dict], dict, float]:
    """The pipeline of every evaluation command (``docs/certify.md``): the plan for the whole
    grid, the figures of this job's pairs (its shard's) on the N evaluation episodes, and the
    certificate: the fixed design's one look from those episodes, the adaptive design's rounds
    (:func:`~cascade_rl.evaluation.certification.certify_pairs`), on one worker pool."""
    torch.set_num_threads(cfg.threads)
    plant = get_plant(cfg.env.plant)
    ics = evaluation_initial_states(plant, cfg.eval.num_initial_states, cfg.eval.seed)
    mismatch = resolve_mismatch(plant, cfg.env, cfg.mismatch)
    deployment = None if mismatch.nominal else draw_deployment(  # episode j's plant: look 0
        plant, mismatch, (cfg.eval.num_initial_states,),
        round_generator(cfg.eval.seed, 0, "deployment"), env=cfg.env)
    conf = cfg.confidence
    num_pairs = len(next(iter(gains.values()))) if gains else 0
    mine = shard_pairs(num_pairs, cfg.shard.index, cfg.shard.count) if num_pairs else []
    state = round_state(cfg, gains, run_dir)
    t0 = time.perf_counter()
    with WorkerPool(cfg.workers) as pool:
        rows = evaluate_gain_grid(
            policy, {k: [v[i] for i in mine] for k, v in gains.items()}, ics, env=cfg.env,
            inner_loop=cfg.inner_loop, delta=cfg.delta, lyapunov_margin=cfg.lyapunov_margin,
            seed=cfg.eval.seed, device=cfg.device, compile=cfg.compile, pool=pool,
            deployment=deployment, **certificate_kwargs(conf, num_pairs),
        )
        settings = run_settings(
            cfg.policy, env=cfg.env, inner_loop=cfg.inner_loop,
            num_initial_states=cfg.eval.num_initial_states, seed=cfg.eval.seed,
            delta=cfg.delta, lyapunov_margin=cfg.lyapunov_margin, device=cfg.device,
            threads=cfg.threads,
        )
        settings.update(certificate_settings(conf, max(num_pairs, 1)))
        settings["mismatch"] = mismatch.as_dict()
        settings["workers"] = pool.workers
        settings["tanh"] = getattr(policy, "tanh", "torch")  # the kernel the rollouts ran
        if cfg.shard.count > 1:
            settings["shard"] = {"index": cfg.shard.index, "count": cfg.shard.count,
                                 "pairs": list(mine)}
        if conf.design == "adaptive" and rows:
            rows, settings["certificate"] = _adaptive(cfg, policy, gains, rows, mine, state,
                                                      pool, mismatch)
    wall = time.perf_counter() - t0
    rows = refuse_bounds(rows, mismatch)  # Theorem 1 assumes the nominal plant
    return rows, settings, wall


def plan_key(cfg, gains: dict[str, list[float]]) -> dict:
    """What a certification's finished rounds depend on, and a resume must match: the
    statement (target, level, region), the plan (design, rounds, sizes, error spending), the
    grid, the seed, the policy file's SHA-256, the plant's env and inner-loop configs (its
    own gains aside: the grid's are used), the compiled step, the tanh kernel and the shard."""
    from dataclasses import asdict

    conf = cfg.confidence
    plan = make_plan(conf, max(len(next(iter(gains.values()))), 1), cfg.eval.num_initial_states)
    names = set(get_plant(cfg.env.plant).gain_names)
    return {"target_failure": float(conf.target_failure), "level": float(conf.level),
            "region": conf.region, "design": conf.design, "rounds": int(conf.rounds),
            "first_round": int(conf.first_round), "final_share": float(conf.final_share),
            "sizes": list(plan.sizes), "alphas": list(plan.alphas),
            "grid": {k: [float(x) for x in v] for k, v in gains.items()},
            "seed": int(cfg.eval.seed),
            "policy": _policy_sha256(cfg.policy),
            "env": asdict(cfg.env),
            "inner_loop": {k: v for k, v in asdict(cfg.inner_loop).items() if k not in names},
            "compile": bool(cfg.compile), "tanh": cfg.tanh,
            "shard": [cfg.shard.index, cfg.shard.count], "mismatch": asdict(cfg.mismatch)}


def _policy_sha256(path) -> str:
    from cascade_rl.evaluation.grid_output import file_sha256

    return file_sha256(Path(path).resolve())


#: The adaptive certificate's finished rounds, in the run dir (:class:`RoundState`).
STATE_FILE = "certificate_state.json"


def round_state(cfg, gains: dict[str, list[float]], run_dir) -> RoundState | None:
    """The run dir's :class:`~cascade_rl.evaluation.certification.RoundState` of an adaptive
    certificate (``None`` for the fixed design or without a run dir); with ``resume=true`` a
    saved state of another plan is refused here, before any work (``ValueError``, one
    line)."""
    if cfg.confidence.design != "adaptive" or run_dir is None or not gains:
        return None
    state = RoundState(Path(run_dir) / STATE_FILE, plan_key(cfg, gains), resume=cfg.resume)
    state.load()
    return state


def grid_of(cfg) -> dict[str, list[float]]:
    """The pairs a ``sweep`` (``grid``) or ``certify`` (``gains``, else the inner loop's pair)
    config evaluates, as paired lists."""
    if hasattr(cfg, "report"):
        return grid_pairs(cfg.grid)
    plant = get_plant(cfg.env.plant)
    return grid_pairs(cfg.gains or {k: [v] for k, v in plant.gain_values(cfg.inner_loop).items()})


def preflight(cfg, run_dir) -> None:
    """What a ``sweep``/``certify`` run checks before any work besides its config: a resume's
    saved plan (:func:`round_state`)."""
    round_state(cfg, grid_of(cfg), run_dir)


def certificate_settings(conf, num_pairs: int) -> dict:
    """The ``settings`` entries that say which statement the certificate makes:
    ``confidence_level`` (the stated level), ``target_failure``, ``region`` (``joint``:
    simultaneously over the pairs; ``per_pair``), ``correction`` (``"Bonferroni"`` or
    ``None``), ``pair_confidence_level`` (each pair's bound) and ``design``.

    Examples:
        >>> from cascade_rl.config import ConfidenceConfig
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


def _adaptive(cfg, policy, gains: dict[str, list[float]], rows: list[dict], mine: list[int],
              state, pool, mismatch=None):
    """The certificate columns of ``rows`` (this job's pairs ``mine``) from the adaptive rounds
    (:func:`~cascade_rl.evaluation.certification.certify_pairs`) and its summary."""
    conf = cfg.confidence
    plan = make_plan(conf, len(next(iter(gains.values()))), cfg.eval.num_initial_states)
    res = certify_pairs(policy, gains, plan, env=cfg.env, inner_loop=cfg.inner_loop,
                        seed=cfg.eval.seed, device=cfg.device, compile=cfg.compile,
                        block_envs=cfg.block_envs, pairs=mine, state=state, pool=pool,
                        log=print, mismatch=mismatch)
    out = []
    for row, pair in zip(rows, res["pairs"]):
        out.append({**row, "failure_count": pair["failure_count"],
                    "failure_upper": pair["failure_upper"],
                    "certified": pair["decision"] == "certified",
                    "refuted": pair["decision"] == "refuted",
                    "certificate_episodes": pair["episodes"]})
    summary = {"sizes": list(plan.sizes), "alphas": list(plan.alphas),
               "rounds": res["rounds"], "episodes": res["episodes"],
               "wall_time_s": res["wall_time_s"], "resumed_rounds": res["resumed_rounds"],
               "block_envs": int(cfg.block_envs),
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
    rows, settings, wall = _evaluate(cfg, policy, grid_pairs(cfg.grid), run_dir)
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
    rows, settings, wall = _evaluate(cfg, policy, pairs, run_dir)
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
