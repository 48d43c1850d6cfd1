"""The per-seed table of a training multirun: does each seed do the task, and does it transfer?

    python -m cascade_rl.train -m seed=0,1,2,3,4,5 [experiment=paper] hydra/launcher=joblib
    python -m cascade_rl.report multirun/train/<date> [--n 1000] [--eval-seed 99991]

The multirun trains (each job writes ``summary.json``: iterations, ``trained_at`` and the
training's wall time ``train_seconds``); the report then judges each job's policy on ``n``
initial conditions drawn from the plant's distribution with a seed no training uses
(``eval_seed``; training evaluates on seed 2024):

- on the reduced model: failure probability, the fraction of episodes that end inside the goal
  ball (final distance < the job's ``eval.goal_radius``), mean final distance, mean reference
  variation ``D``;
- on the sweep config's gain grid (no noise, the same ``n`` initial conditions at every pair):
  failing pairs, certified pairs (the sweep config's ``confidence``: jointly over the grid at
  95 %, failure <= 0.01, by default) and their region, the worst pair, the plant's own
  figures around the paper's region where it declares them (``paper_region``: the quadrotor's,
  :func:`~cascade_rl.plants.quadrotor.paper_region.paper_region`), and the Spearman rank
  correlation of failure with tracking error.

A seed's judgement is kept in its job dir (``judgement.json``, reused while ``n``, ``eval_seed``,
the sweep overrides and the policy file are unchanged), so the report runs again cheaply. The
table (one row per seed; the mean and the spread, min-max and standard deviation, of each
figure; the seeds that do the task and those that transfer) is written as ``seeds.json`` and
``seeds.md`` and printed.
"""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

from omegaconf import OmegaConf

from cascade_rl.config.checks import ConfigError
from cascade_rl.io import atomic_write_json, atomic_write_text, read_json_file

__all__ = ["SUMMARY_FILE", "JUDGEMENT_FILE", "is_training_multirun", "training_jobs", "judge",
           "seed_rows", "aggregate", "markdown", "report_seeds"]

#: What a training job writes beside its policy (``cascade_rl.train``).
SUMMARY_FILE = "summary.json"
#: A seed's kept judgement (in its job dir).
JUDGEMENT_FILE = "judgement.json"
P = "failure_probability"
#: Figures given a mean and spread over the seeds.
FIGURES = ("train_seconds", "trained_at", "reduced_failure", "in_ball", "final_distance", "D",
           "pairs_failing", "pairs_failing_outside", "certified_pairs")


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


def training_jobs(root: str | Path) -> list[Path]:
    """The job dirs of a training multirun under ``root`` (each holds ``.hydra/config.yaml``
    of a ``train`` job), in job order."""
    root = Path(root)
    if not root.is_dir():
        return []
    jobs = []
    for hydra_dir in root.rglob(".hydra"):
        cfg = hydra_dir / "hydra.yaml"
        if cfg.is_file() and OmegaConf.load(cfg).hydra.job.name == "train":
            jobs.append(hydra_dir.parent)
    return sorted(jobs, key=lambda d: (len(d.parts), d.name.zfill(8), str(d)))


def is_training_multirun(root: str | Path) -> bool:
    """Whether ``root`` holds the jobs of a ``cascade_rl.train`` multirun."""
    return bool(training_jobs(root))


def judge(policy_path: str | Path, sweep, *, n: int, eval_seed: int, goal_radius: float) -> dict:
    """The reduced-model and gain-grid figures of one trained policy (the module doc), on the
    composed sweep settings ``sweep`` (a :class:`~cascade_rl.config.SweepConfig`)."""
    from cascade_rl.evaluation.gain_grid import evaluate_gain_grid
    from cascade_rl.evaluation.jobs import certificate_kwargs, grid_pairs
    from cascade_rl.evaluation.rollout import (
        episode_figures,
        evaluation_initial_states,
        rollout_records,
    )
    from cascade_rl.plants import get_plant
    from cascade_rl.policy.file import load_eval_policy

    env = sweep.env
    plant = get_plant(env.plant)
    policy = load_eval_policy(policy_path, env=env)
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
    rows = evaluate_gain_grid(policy, pairs, ics, env=env, inner_loop=sweep.inner_loop,
                              seed=eval_seed, **certificate_kwargs(conf, m))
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


def _sweep_settings(compose, policy_path, plant_name: str, sweep_overrides):
    """The judgement's sweep settings: ``compose("sweep", overrides)`` (the entry point's
    :func:`~cascade_rl.config.settings.compose_settings`) with ``sweep_overrides``.

    Raises:
        ConfigError: a bad override, or a sweep plant other than ``plant_name``.
    """
    sweep = compose("sweep", [f"policy={policy_path}", *sweep_overrides])
    if sweep.env.plant != plant_name:  # the policy would not fit
        raise ConfigError(f"invalid config value --sweep env.plant={sweep.env.plant!r}: the "
                          f"judgement runs the trained policy, so it needs the training's plant "
                          f"{plant_name!r} (e.g. --sweep env={plant_name})")
    return sweep


def seed_rows(root: str | Path, compose, *, n: int = 1000, eval_seed: int = 99991,
              sweep_overrides: list[str] = ()) -> tuple[list[dict], list[dict]]:
    """``(rows, missing)``: one judged row per finished training job under ``root`` (seed,
    overrides, time to trained, trained at, iterations, frames and :func:`judge`'s figures),
    and each job without a result (``{"job", "overrides", "why"}``). ``compose`` is
    :func:`~cascade_rl.config.settings.compose_settings` (passed in by the entry point: reporting
    sits below the config's composition).

    Raises:
        ConfigError: ``n`` < 1, or no training job under ``root``.
    """
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ConfigError(f"invalid value --n={n!r}: allowed an integer >= 1")
    jobs = training_jobs(root)
    if not jobs:
        raise ConfigError(f"invalid report source {root}: no cascade_rl.train job under it "
                          "(a training multirun dir holds <job>/.hydra/hydra.yaml)")
    done, missing = [], []
    for job in jobs:
        cfg = OmegaConf.load(job / ".hydra" / "config.yaml")
        overrides = list(OmegaConf.load(job / ".hydra" / "overrides.yaml"))
        policy = job / cfg.output
        if (job / SUMMARY_FILE).is_file() and policy.is_file():
            done.append((job, cfg, overrides, policy))
            continue
        why = ("failed: " + read_json_file(job / "job_failed.json")["error"]
               if (job / "job_failed.json").is_file() else f"no {SUMMARY_FILE} (unfinished)")
        missing.append({"job": str(job), "overrides": overrides, "why": why})
    sweeps = [_sweep_settings(compose, policy, str(cfg.env.plant), sweep_overrides)
              for _, cfg, _, policy in done]  # every job's sweep settings, before any work
    rows = []
    for (job, cfg, overrides, policy), sweep in zip(done, sweeps):
        summary = read_json_file(job / SUMMARY_FILE)
        conf = sweep.confidence  # a judgement kept under another statement is judged again
        key = {"n": n, "eval_seed": eval_seed, "sweep_overrides": list(sweep_overrides),
               "policy_mtime_ns": policy.stat().st_mtime_ns,
               "confidence": [conf.region, conf.level, conf.target_failure]}
        kept = job / JUDGEMENT_FILE
        judged = read_json_file(kept) if kept.is_file() else None
        if judged is None or judged.get("key") != key:
            judged = {"key": key, **judge(policy, sweep, n=n, eval_seed=eval_seed,
                                          goal_radius=float(cfg.eval.goal_radius))}
            atomic_write_json(judged, kept)
        rows.append({"job": str(job), "seed": int(cfg.seed), "overrides": overrides,
                     "train_seconds": summary["train_seconds"],
                     "iterations": summary.get("iterations"), "frames": summary.get("frames"),
                     "trained_at": summary.get("trained_at"),
                     **{k: v for k, v in judged.items() if k != "key"}})
    return rows, missing


def aggregate(rows: list[dict]) -> dict:
    """Per figure of :data:`FIGURES`: ``{"mean", "std", "min", "max", "seeds"}`` over the seeds
    that have it (``trained_at`` is None for a seed never trained), and the counts of seeds that
    do the task and that transfer.

    Examples:
        >>> s = aggregate([{"D": 0.2, "task_done": True, "transfer_holds": True},
        ...                {"D": 0.4, "task_done": True, "transfer_holds": False}])
        >>> s["D"]["mean"], s["D"]["min"], s["D"]["max"], s["task_done"], s["transfer_holds"]
        (0.30000000000000004, 0.2, 0.4, 2, 1)
    """
    out = {}
    for key in FIGURES:
        vals = [float(r[key]) for r in rows if r.get(key) is not None]
        out[key] = {"mean": statistics.fmean(vals) if vals else None,
                    "std": statistics.stdev(vals) if len(vals) > 1 else None,
                    "min": min(vals, default=None), "max": max(vals, default=None),
                    "seeds": len(vals)}
    out["seeds"] = len(rows)
    out["task_done"] = sum(bool(r.get("task_done")) for r in rows)
    out["transfer_holds"] = sum(bool(r.get("transfer_holds")) for r in rows)
    return out


def _region(r: dict) -> str:
    reg = r.get("certified_region")
    return "none" if not reg else ", ".join(f"{g} {lo:g}-{hi:g}" for g, (lo, hi) in reg.items())


def _fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def markdown(rows: list[dict], stats: dict) -> str:
    """The per-seed table (docs/transfer.md's columns), then one line per figure (mean,
    spread) and the counts. On a grid without the paper's region the pair columns count every
    pair."""
    c = next((r["certificate"] for r in rows if r.get("certificate")), None)
    statement = ("95 %, ≤ 0.01" if c is None else  # judgements kept before the statement was
                 f"{'jointly' if c['region'] == 'joint' else 'per pair'} at "
                 f"{100 * c['level']:g} %, ≤ {c['target_failure']:g}")
    head = ("| seed | time to trained (s) | trained at | reduced failure | in ball | "
            "final distance (m) | D (rad) | pairs failing outside / inside | worst pair outside"
            f" | max failure ω_n ≥ 6 | rank corr. failure–tracking | certified pairs "
            f"({statement}): region | task done | transfer holds |")
    lines = [head, "|" + " --- |" * 14]
    for r in rows:
        w = r.get("worst_outside") or r["worst"]
        worst = ", ".join(f"{w[g]:g}" for g in r["gain_names"] if g in w)
        pairs = (str(r["pairs_failing"]) if r["pairs_failing_outside"] is None
                 else f"{r['pairs_failing_outside']} / {r['pairs_failing_inside']}")
        holds = {None: "-", True: "yes", False: "no"}[r["transfer_holds"]]
        lines.append(
            f"| {r['seed']} | {r['train_seconds']:.0f} | {_fmt(r['trained_at'], 'd')} | "
            f"{r['reduced_failure']:.3f} | {100 * r['in_ball']:.1f} % | "
            f"{r['final_distance']:.3f} | {r['D']:.3f} | {pairs} | ({worst}): {w[P]:.3f} | "
            f"{_fmt(r.get('max_failure_omega_ge_6'), '.3f')} | "
            f"{_fmt(r['rank_corr_failure_tracking'], '.2f')} | "
            f"{r['certified_pairs']}: {_region(r)} | {'yes' if r['task_done'] else 'no'} | "
            f"{holds} |")
    lines += ["", "| figure | mean | std | min | max | seeds |",
              "| --- | --- | --- | --- | --- | --- |"]
    for key in FIGURES:
        s = stats[key]
        lines.append(f"| {key} | {_fmt(s['mean'], '.4g')} | {_fmt(s['std'], '.3g')} | "
                     f"{_fmt(s['min'], '.4g')} | {_fmt(s['max'], '.4g')} | {s['seeds']} |")
    lines += ["", f"task done (reduced failure <= 0.025, >= 90 % in ball): "
                  f"{stats['task_done']}/{stats['seeds']}; transfer holds: "
                  f"{stats['transfer_holds']}/{stats['seeds']}"]
    return "\n".join(lines)


def report_seeds(root: str | Path, compose, out: str | Path | None = None, *, n: int = 1000,
                 eval_seed: int = 99991, sweep_overrides: list[str] = ()) -> dict:
    """Judges every seed of the training multirun ``root`` (:func:`seed_rows`), writes
    ``seeds.json`` (``{"n", "eval_seed", "sweep_overrides", "rows", "missing", "stats"}``) and
    ``seeds.md`` to ``out`` (default ``root``), prints the table and returns the document.

    Raises:
        ConfigError: see :func:`seed_rows`.
    """
    out = Path(out) if out is not None else Path(root)
    rows, missing = seed_rows(root, compose, n=n, eval_seed=eval_seed,
                              sweep_overrides=sweep_overrides)
    stats = aggregate(rows)
    doc = {"n": n, "eval_seed": eval_seed, "sweep_overrides": list(sweep_overrides),
           "rows": rows, "missing": missing, "stats": stats}
    text = (f"N = {n} initial conditions, eval seed {eval_seed}\n\n"
            + markdown(rows, stats) + "".join(
                f"\nmissing: job {m['job']} ({' '.join(m['overrides'])}): {m['why']}"
                for m in missing) + "\n")
    atomic_write_json(doc, out / "seeds.json")
    atomic_write_text(text, out / "seeds.md")
    print(text + f"written {out / 'seeds.json'} and {out / 'seeds.md'}")
    return doc
