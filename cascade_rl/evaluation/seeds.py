"""One trained policy judged for the per-seed table (:mod:`cascade_rl.reporting.seeds`): the
reduced-model figures and the gain grid's (failing and certified pairs, the paper's region, the
transfer target, the rank correlation of failure with tracking error), and the judgement kept
in the job dir (``judgement.json``) while its key is unchanged.

The computation lives here; the report only reads, validates and draws.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from cascade_rl.io import atomic_write_json

__all__ = ["JUDGEMENT_FILE", "judge", "judge_job", "P"]

#: A seed's kept judgement (in its job dir).
JUDGEMENT_FILE = "judgement.json"
P = "failure_probability"


def _spearman(x: list[float], y: list[float]) -> float | None:
    """Spearman's rank correlation (average ranks for ties); None when a side is constant.

    Examples:
        >>> _spearman([1, 2, 3], [10, 30, 20])
        0.5
    """
    def ranks(v):
        order = sorted(range(len(v)), key=v.__getitem__)
        r = [0.0] * len(v)
        i = 0
        while i < len(v):
            j = i
            while j + 1 < len(v) and v[order[j + 1]] == v[order[i]]:
                j += 1
            for k in range(i, j + 1):
                r[order[k]] = (i + j) / 2.0
            i = j + 1
        return r

    rx, ry = ranks(x), ranks(y)
    mx, my = sum(rx) / len(rx), sum(ry) / len(ry)
    sxy = sum((a - mx) * (b - my) for a, b in zip(rx, ry))
    sxx = sum((a - mx) ** 2 for a in rx)
    syy = sum((b - my) ** 2 for b in ry)
    return None if sxx == 0 or syy == 0 else sxy / math.sqrt(sxx * syy)


def judge(policy_path: str | Path, sweep, *, n: int, eval_seed: int, goal_radius: float) -> dict:
    """The reduced-model and gain-grid figures of one trained policy (the module doc), on the
    composed sweep settings ``sweep`` (a :class:`~cascade_rl.config.SweepConfig`)."""
    from cascade_rl.evaluation.certification import round_generator
    from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
    from cascade_rl.evaluation.jobs import certificate_kwargs, grid_pairs
    from cascade_rl.evaluation.rollout import (
        episode_figures,
        evaluation_initial_states,
        rollout_records,
    )
    from cascade_rl.plants import get_plant
    from cascade_rl.plants.mismatch import draw_deployment, refuse_bounds, resolve_mismatch
    from cascade_rl.policy.file import load_eval_policy

    env = sweep.env
    plant = get_plant(env.plant)
    policy = load_eval_policy(policy_path, env=env, tanh=sweep.tanh)
    ics = evaluation_initial_states(plant, n, eval_seed)
    red = plant.make_reduced_env(env, n, cost_margin=0.0, seed=eval_seed)
    fig = episode_figures(rollout_records(red, policy, ics, plant=plant), plant)
    out = {
        "reduced_failure": fig["failed"].float().mean().item(),
        "in_ball": (fig["final_distance"] < goal_radius).float().mean().item(),
        "final_distance": fig["final_distance"].mean().item(),
        "D": fig["reference_variation"].mean().item(),
    }
    t0 = time.perf_counter()
    pairs, conf = grid_pairs(sweep.grid), sweep.confidence
    m = len(next(iter(pairs.values()))) if pairs else 1
    mismatch = resolve_mismatch(plant, env, sweep.mismatch)  # --sweep mismatch=<option>
    deployment = None if mismatch.nominal else draw_deployment(
        plant, mismatch, (n,), round_generator(eval_seed, 0, "deployment"), env=env)
    rows = evaluate_gain_grid(policy, pairs, ics, env=env, inner_loop=sweep.inner_loop,
                              seed=eval_seed, deployment=deployment,
                              **certificate_kwargs(conf, m))
    rows = refuse_bounds(rows, mismatch)
    out["grid_seconds"] = time.perf_counter() - t0
    names = list(plant.gain_names)
    cert = [r for r in rows if r["certified"]]
    worst = max(rows, key=lambda r: r[P])
    out.update({
        "gain_names": names,
        "pairs_failing": sum(r[P] > 0 for r in rows),
        "worst": {**{g: worst[g] for g in names}, P: worst[P]},
        "certified_pairs": len(cert),
        "certificate": {"region": conf.region, "level": conf.level,
                        "mismatch": mismatch.describe(),
                        "target_failure": conf.target_failure, "pairs": m},
        "certified_region": {g: [min(r[g] for r in cert), max(r[g] for r in cert)]
                             for g in names} if cert else None,
        "closed_loop_D": sum(r["D"] for r in rows) / len(rows),
        "rank_corr_failure_tracking": _spearman([r[P] for r in rows],
                                                [r["tracking_error"] for r in rows]),
        "grid": [{k: r[k] for k in (*names, P, "tracking_error", "D")} for r in rows],
    })
    region = getattr(plant, "paper_region", None)  # the plant's own claim, if it makes one
    out.update(region(rows) if region is not None else {
        "pairs_failing_outside": None, "pairs_failing_inside": None, "transfer_holds": None})
    out["task_done"] = out["reduced_failure"] <= 0.025 and out["in_ball"] >= 0.9
    return out


def judge_job(job: Path, policy: Path, sweep, *, n: int, eval_seed: int, sweep_overrides,
              goal_radius: float, kept: dict | None) -> dict:
    """The judgement of one job's ``policy``: ``kept`` (the job's validated ``judgement.json``,
    or ``None``) when its key matches, else :func:`judge` again, written to the job dir."""
    conf = sweep.confidence  # a judgement kept under another statement is judged again
    key = {"n": n, "eval_seed": eval_seed, "sweep_overrides": list(sweep_overrides),
           "policy_mtime_ns": policy.stat().st_mtime_ns,
           "confidence": [conf.region, conf.level, conf.target_failure]}
    if kept is not None and kept.get("key") == key:
        return kept
    judged = {"key": key, **judge(policy, sweep, n=n, eval_seed=eval_seed,
                                  goal_radius=goal_radius)}
    atomic_write_json(judged, job / JUDGEMENT_FILE, root=job)
    return judged
