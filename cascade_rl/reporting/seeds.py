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

Every file read from a job is validated first (:func:`read_job`: YAML and JSON that parse, the
fields used, in range and finite, the policy path inside the job dir); a damaged job is one
``skipped:`` line naming the file and the field, and the table is made from the others (and
says so). A kept judgement that does not validate is judged again. The judging itself is
:mod:`cascade_rl.evaluation.seeds`'.

A seed's judgement is kept in its job dir (``judgement.json``, reused while ``n``, ``eval_seed``,
the sweep overrides and the policy file are unchanged), so the report runs again cheaply. The
table (one row per seed; the mean and the spread, min-max and standard deviation, of each
figure; the seeds that do the task and those that transfer) is written as ``seeds.json`` and
``seeds.md`` and printed.
"""

from __future__ import annotations

import math
import statistics
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from cascade_rl.config.checks import ConfigError
from cascade_rl.config.common import MAX_SEED
from cascade_rl.evaluation.seeds import JUDGEMENT_FILE, P, judge, judge_job
from cascade_rl.io import atomic_write_json, atomic_write_text, read_json_file

__all__ = ["SUMMARY_FILE", "JUDGEMENT_FILE", "MAX_N", "BadJob", "is_training_multirun",
           "training_jobs", "scan_jobs", "read_job", "check_judgement", "judge", "seed_rows",
           "aggregate", "markdown", "report_seeds"]

#: What a training job writes beside its policy (``cascade_rl.train``).
SUMMARY_FILE = "summary.json"
#: The most initial conditions per judgement (``--n``; ``eval.num_initial_states``' range).
MAX_N = 1_000_000
#: Figures given a mean and spread over the seeds.
FIGURES = ("train_seconds", "trained_at", "reduced_failure", "in_ball", "final_distance", "D",
           "pairs_failing", "pairs_failing_outside", "certified_pairs")
#: The largest count or time a job's files may hold (a training makes fewer than 1e15 frames).
_MAX_COUNT = 10**15


class BadJob(ValueError):
    """A job's file that does not validate: the message names the file and the field."""


def _yaml(path: Path):
    try:
        return OmegaConf.load(path)
    except Exception as err:  # any parse error of a damaged file
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise BadJob(f"{path}: not a readable YAML file ({first})") from None


def _json(path: Path):
    try:
        return read_json_file(path)
    except (OSError, ValueError) as err:
        raise BadJob(str(err) if isinstance(err, ValueError) else
                     f"{path}: cannot be read ({err.strerror or err})") from None


def _select(path: Path, node, key: str):
    try:
        return OmegaConf.select(node, key, throw_on_missing=True)
    except Exception as err:  # interpolation errors, missing values
        raise BadJob(f"{path}: {key}: {type(err).__name__}") from None


def _number(path, key: str, value, lo: float, hi: float, *, integer: bool = False,
            optional: bool = False, lo_open: bool = False):
    """``value`` checked: a finite number (an integer with ``integer``) in ``[lo, hi]``."""
    if value is None and optional:
        return None
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
          and math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
          and (not integer or float(value).is_integer()))
    if not ok:
        what = "an integer" if integer else "a finite number"
        span = f"{int(lo)}, {int(hi)}" if integer else f"{lo:g}, {hi:g}"
        raise BadJob(f"{path}: {key}={value!r}: allowed {what} in {'(' if lo_open else '['}"
                     f"{span}]{' or null' if optional else ''}")
    return int(value) if integer else float(value)


def scan_jobs(root: str | Path) -> tuple[list[Path], list[dict]]:
    """``(jobs, bad)``: the job dirs of a training multirun under ``root`` (each holds
    ``.hydra/hydra.yaml`` of a ``train`` job), in job order, and each job dir whose
    ``hydra.yaml`` cannot tell (garbled, no ``hydra.job.name``): ``{"job", "why"}``."""
    root = Path(root)
    if not root.is_dir():
        return [], []
    jobs, bad = [], []
    for hydra_dir in root.rglob(".hydra"):
        cfg = hydra_dir / "hydra.yaml"
        if not cfg.is_file():
            continue
        try:
            name = _select(cfg, _yaml(cfg), "hydra.job.name")
            if not isinstance(name, str) or not name:
                raise BadJob(f"{cfg}: hydra.job.name={name!r}: allowed a job name (train)")
        except BadJob as err:
            bad.append({"job": str(hydra_dir.parent), "why": str(err)})
            continue
        if name == "train":
            jobs.append(hydra_dir.parent)
    order = lambda d: (len(d.parts), d.name.zfill(8), str(d))  # noqa: E731
    return sorted(jobs, key=order), sorted(bad, key=lambda b: order(Path(b["job"])))


def training_jobs(root: str | Path) -> list[Path]:
    """The job dirs of a training multirun under ``root`` (:func:`scan_jobs`)."""
    return scan_jobs(root)[0]


def is_training_multirun(root: str | Path) -> bool:
    """Whether ``root`` holds the jobs of a ``cascade_rl.train`` multirun."""
    return bool(training_jobs(root))


def read_job(job: Path) -> dict:
    """A training job's files, validated: ``{"job", "seed", "plant", "goal_radius", "policy",
    "overrides", "summary", "failed"}`` (``summary``/``failed`` ``None`` when absent).

    ``.hydra/config.yaml``: ``seed`` an integer in range, ``env.plant`` a name,
    ``eval.goal_radius`` a finite number > 0, ``output`` a file name whose path stays inside the
    job dir (``../../good.pt`` is refused: the report judges only the job's own policy);
    ``.hydra/overrides.yaml``: a list of strings; ``summary.json``: a mapping with
    ``train_seconds`` (finite, >= 0) and ``iterations``, ``frames``, ``trained_at`` (integers
    >= 0 or null, ``trained_at <= iterations``); ``job_failed.json``: a mapping with an
    ``error`` string.

    Raises:
        BadJob: naming the file and the field.
    """
    job = Path(job)
    cfg_path, ov_path = job / ".hydra" / "config.yaml", job / ".hydra" / "overrides.yaml"
    cfg = _yaml(cfg_path)
    if not isinstance(cfg, DictConfig):
        raise BadJob(f"{cfg_path}: a mapping of config keys is needed")
    seed = _number(cfg_path, "seed", _select(cfg_path, cfg, "seed"), 0, MAX_SEED, integer=True)
    plant = _select(cfg_path, cfg, "env.plant")
    if not isinstance(plant, str) or not plant:
        raise BadJob(f"{cfg_path}: env.plant={plant!r}: allowed a plant name")
    radius = _number(cfg_path, "eval.goal_radius", _select(cfg_path, cfg, "eval.goal_radius"),
                     0, 1e12, lo_open=True)
    output = _select(cfg_path, cfg, "output")
    if not isinstance(output, str) or not output.strip():
        raise BadJob(f"{cfg_path}: output={output!r}: allowed the policy's file name")
    policy = (job / output).resolve()
    if not policy.is_relative_to(job.resolve()) or policy == job.resolve():
        raise BadJob(f"{cfg_path}: output={output!r}: allowed a file inside the job dir "
                     f"{job} (it resolves to {policy}; the report judges only the job's own "
                     "policy)")
    overrides = _yaml(ov_path)
    if not isinstance(overrides, ListConfig) or not all(isinstance(o, str) for o in overrides):
        raise BadJob(f"{ov_path}: a list of override strings is needed")
    out = {"job": str(job), "seed": seed, "plant": plant, "goal_radius": radius,
           "policy": policy, "overrides": list(overrides), "summary": None, "failed": None}
    if (job / SUMMARY_FILE).exists():
        out["summary"] = _check_summary(job / SUMMARY_FILE, _json(job / SUMMARY_FILE))
    failed = job / "job_failed.json"
    if failed.exists():
        doc = _json(failed)
        if not isinstance(doc, dict) or not isinstance(doc.get("error"), str):
            raise BadJob(f"{failed}: error: allowed a mapping with an 'error' string")
        out["failed"] = doc["error"]
    return out


def _check_summary(path: Path, doc) -> dict:
    if not isinstance(doc, dict):
        raise BadJob(f"{path}: a mapping is needed, not a {type(doc).__name__}")
    out = {"train_seconds": _number(path, "train_seconds", doc.get("train_seconds"), 0,
                                    1e9)}
    for key in ("iterations", "frames", "trained_at"):
        out[key] = _number(path, key, doc.get(key), 0, _MAX_COUNT, integer=True, optional=True)
    if None not in (out["trained_at"], out["iterations"]) and out["trained_at"] > out[
            "iterations"]:
        raise BadJob(f"{path}: trained_at={out['trained_at']}: allowed at most iterations="
                     f"{out['iterations']}")
    return out


def check_judgement(path: Path, doc) -> dict:
    """A kept ``judgement.json``, validated (the figures the table reads: probabilities in
    [0, 1], finite distances, counts within the grid, every number finite).

    Raises:
        BadJob: naming the file and the field.
    """
    if not isinstance(doc, dict) or not isinstance(doc.get("key"), dict):
        raise BadJob(f"{path}: a mapping with a 'key' mapping is needed")
    _finite_everywhere(path, doc, "")
    grid = doc.get("grid")
    if not isinstance(grid, list) or not grid:
        raise BadJob(f"{path}: grid: a non-empty list of pairs is needed")
    for key in ("reduced_failure", "in_ball"):
        _number(path, key, doc.get(key), 0, 1)
    for key in ("final_distance", "D", "closed_loop_D"):
        _number(path, key, doc.get(key), 0, 1e12)
    for key in ("pairs_failing", "certified_pairs"):
        _number(path, key, doc.get(key), 0, len(grid), integer=True)
    for key in ("pairs_failing_outside", "pairs_failing_inside"):
        _number(path, key, doc.get(key), 0, len(grid), integer=True, optional=True)
    _number(path, "rank_corr_failure_tracking", doc.get("rank_corr_failure_tracking"), -1, 1,
            optional=True)
    names = doc.get("gain_names")
    if not isinstance(names, list) or not names or not all(isinstance(g, str) for g in names):
        raise BadJob(f"{path}: gain_names={names!r}: allowed a list of gain names")
    worst = doc.get("worst")
    if not isinstance(worst, dict) or any(g not in worst for g in names):
        raise BadJob(f"{path}: worst: a mapping with {names} and {P} is needed")
    _number(path, f"worst.{P}", worst.get(P), 0, 1)
    for key in ("task_done",):
        if not isinstance(doc.get(key), bool):
            raise BadJob(f"{path}: {key}={doc.get(key)!r}: allowed true or false")
    if doc.get("transfer_holds") not in (True, False, None):
        raise BadJob(f"{path}: transfer_holds={doc.get('transfer_holds')!r}: allowed true, "
                     "false or null")
    region = doc.get("certified_region")
    if region is not None and (not isinstance(region, dict) or any(
            not isinstance(v, list) or len(v) != 2 for v in region.values())):
        raise BadJob(f"{path}: certified_region={region!r}: allowed null or gain -> [lo, hi]")
    if doc["certified_pairs"] == 0 and region is not None:
        raise BadJob(f"{path}: certified_region: a region with certified_pairs=0")
    return doc


def _finite_everywhere(path: Path, value, where: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise BadJob(f"{path}: {where.lstrip('.') or 'the document'}={value!r}: every number "
                     "must be finite")
    if isinstance(value, dict):
        for k, v in value.items():
            _finite_everywhere(path, v, f"{where}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _finite_everywhere(path, v, f"{where}[{i}]")


def _sweep_settings(compose, policy_path, plant_name: str, sweep_overrides, n: int):
    """The judgement's sweep settings: ``compose("sweep", overrides)`` (the entry point's
    :func:`~cascade_rl.config.settings.compose_settings`) with ``sweep_overrides``, its cost
    for ``n`` initial conditions checked (``limits``, as every command's).

    Raises:
        ConfigError: a bad override, a sweep plant other than ``plant_name``, or a judgement
            above the limits.
    """
    from cascade_rl.config.limits import check_cost

    sweep = compose("sweep", [f"policy={policy_path}", *sweep_overrides])
    if sweep.env.plant != plant_name:  # the policy would not fit
        raise ConfigError(f"invalid config value --sweep env.plant={sweep.env.plant!r}: the "
                          f"judgement runs the trained policy, so it needs the training's plant "
                          f"{plant_name!r} (e.g. --sweep env={plant_name})")
    sweep.eval.num_initial_states = n  # what the judgement runs
    try:
        check_cost(sweep)
    except ConfigError as err:
        raise ConfigError(str(err).replace("eval.num_initial_states", "--n")) from None
    return sweep


def check_n(n) -> int:
    """``--n``: an integer in ``[1, MAX_N]``.

    Raises:
        ConfigError: naming ``--n``.

    Examples:
        >>> check_n(100_000_000)
        Traceback (most recent call last):
        ...
        cascade_rl.config.checks.ConfigError: invalid value --n=100000000: allowed an integer in \
[1, 1000000] (eval.num_initial_states' range)
    """
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= MAX_N:
        raise ConfigError(f"invalid value --n={n!r}: allowed an integer in [1, {MAX_N}] "
                          "(eval.num_initial_states' range)")
    return n


def seed_rows(root: str | Path, compose, *, n: int = 1000, eval_seed: int = 99991,
              sweep_overrides: list[str] = ()) -> tuple[list[dict], list[dict]]:
    """``(rows, missing)``: one judged row per finished training job under ``root`` (seed,
    overrides, time to trained, trained at, iterations, frames and
    :func:`~cascade_rl.evaluation.seeds.judge`'s figures), and each job without a result
    (``{"job", "overrides", "why"}``; a job whose files do not validate, :func:`read_job`, has
    ``"skipped": true`` and its ``why`` names the file and the field). ``compose`` is
    :func:`~cascade_rl.config.settings.compose_settings` (passed in by the entry point:
    reporting sits below the config's composition).

    Raises:
        ConfigError: ``n`` out of range, no training job under ``root``, or no job readable.
    """
    check_n(n)
    jobs, bad = scan_jobs(root)
    if not jobs:
        raise ConfigError(f"invalid report source {root}: no cascade_rl.train job under it "
                          "(a training multirun dir holds <job>/.hydra/hydra.yaml)")
    done, missing = [], [{"job": b["job"], "overrides": [], "why": b["why"], "skipped": True}
                         for b in bad]
    for job in jobs:
        try:
            info = read_job(job)
        except BadJob as err:
            missing.append({"job": str(job), "overrides": [], "why": str(err), "skipped": True})
            continue
        if info["summary"] is not None and info["policy"].is_file():
            done.append(info)
            continue
        why = ("failed: " + info["failed"] if info["failed"] is not None
               else f"no {SUMMARY_FILE} (unfinished)" if info["summary"] is None
               else f"no policy file {info['policy'].name} (unfinished)")
        missing.append({"job": str(job), "overrides": info["overrides"], "why": why})
    sweeps = [_sweep_settings(compose, d["policy"], d["plant"], sweep_overrides, n)
              for d in done]  # every job's sweep settings, before any work
    rows = []
    for d, sweep in zip(done, sweeps):
        job = Path(d["job"])
        kept = None
        if (job / JUDGEMENT_FILE).exists():
            try:
                kept = check_judgement(job / JUDGEMENT_FILE, _json(job / JUDGEMENT_FILE))
            except BadJob as err:
                print(f"note: {err}; judged again")
        judged = judge_job(job, d["policy"], sweep, n=n, eval_seed=eval_seed,
                           sweep_overrides=sweep_overrides, goal_radius=d["goal_radius"],
                           kept=kept)
        rows.append({"job": d["job"], "seed": d["seed"], "overrides": d["overrides"],
                     **d["summary"], **{k: v for k, v in judged.items() if k != "key"}})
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
    skipped = [m for m in missing if m.get("skipped")]
    note = (f"the table is made from {len(rows)} jobs: {len(skipped)} skipped (a damaged file, "
            "listed below)\n\n" if skipped else "")
    text = (f"N = {n} initial conditions, eval seed {eval_seed}\n\n" + note
            + markdown(rows, stats) + "".join(
                f"\nmissing: job {m['job']} ({' '.join(m['overrides'])}): {m['why']}"
                for m in missing if not m.get("skipped")) + "".join(
                f"\nskipped: job {m['job']}: {m['why']}" for m in skipped) + "\n")
    atomic_write_json(doc, out / "seeds.json")
    atomic_write_text(text, out / "seeds.md")
    print(text + f"written {out / 'seeds.json'} and {out / 'seeds.md'}")
    return doc
