"""Adaptive vs fixed certification of the whole gain grid at several targets, in one run.

For each ``--targets`` value (default 1e-2, 1e-3, 1e-4) and the sweep's grid (the paper's
11 × 9 for the quadrotor), it runs

- the **adaptive** design (``confidence.design=adaptive``): the joint (Bonferroni) error-spending
  plan of :func:`~cascade_rl.safety.sequential.plan_rounds` over ``--rounds`` rounds from
  ``--first`` episodes per pair, only the undecided pairs re-run each round
  (:func:`~cascade_rl.evaluation.certification.certify_pairs`);
- the **fixed** design with the fewest episodes per pair that can certify a pair at all jointly
  (``N = zero_failure_n(1 - a/m, target)``: the pairs without failure need it under any fixed
  design), on the same code path with fresh initial conditions, one look at ``1 - a/m``.

and prints (and with ``--out`` writes as ``adaptive_certification.{md,json}``) the episodes,
the wall time and the decisions of both, the pairs where they differ, and where the adaptive
design's episodes went: to the pairs it certified (a pair without failures needs ``n_R >= N``
under any design, the spending makes it a little more), to the pairs it refuted (stopped at an
early look: the saving) and to those left undecided. With ``--fixed-measure-max E`` a fixed
design of more than ``E`` episodes is not run: its wall time is estimated from the adaptive
run's episodes per second at the same target (marked ``est.``) and its decisions are not
given.

Usage::

    python -m cascade_rl.main --results /tmp/cert_results        # a trained policy, once
    python benchmarks/adaptive_certification.py --policy /tmp/cert_results/policy.pt
    python benchmarks/adaptive_certification.py --policy P --targets 1e-2 1e-3 --compile
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import torch

from cascade_rl.config.settings import compose_settings
from cascade_rl.evaluation.certification import DEFAULT_BLOCK_ENVS, certify_pairs
from cascade_rl.evaluation.jobs import grid_pairs
from cascade_rl.io import atomic_write_json, atomic_write_text
from cascade_rl.policy.file import load_eval_policy
from cascade_rl.safety.confidence import zero_failure_n
from cascade_rl.safety.sequential import plan_fixed, plan_rounds


def _where(res: dict) -> dict:
    """Episodes of the adaptive design by the decision they ended in."""
    out = {}
    for word in ("certified", "refuted", "undecided"):
        pairs = [p for p in res["pairs"] if p["decision"] == word]
        out[word] = {"pairs": len(pairs), "episodes": sum(p["episodes"] for p in pairs)}
    return out


def run_target(policy, cfg, target: float, args) -> dict:
    gains = grid_pairs(cfg.grid)
    m = len(next(iter(gains.values())))
    level = cfg.confidence.level
    kw = {"env": cfg.env, "inner_loop": cfg.inner_loop, "seed": args.seed, "device": "cpu",
          "compile": args.compile, "block_envs": args.block_envs, "workers": args.workers}
    plan = plan_rounds(target, level, m, region="joint", rounds=args.rounds, first=args.first,
                       final_share=args.final_share)
    print(f"target {target:g}: adaptive, looks at {list(plan.sizes)} episodes per pair",
          flush=True)
    ada = certify_pairs(policy, gains, plan, log=lambda s: print(s, flush=True), **kw)
    n_fix = zero_failure_n(1.0 - (1.0 - level) / m, target)
    fixed_eps = m * n_fix
    row = {"target": target, "num_pairs": m, "plan": {"sizes": list(plan.sizes),
                                                      "alphas": list(plan.alphas)},
           "adaptive": {"episodes": ada["episodes"], "wall_time_s": ada["wall_time_s"],
                        "rounds": ada["rounds"], "where": _where(ada), "pairs": ada["pairs"]},
           "fixed": {"episodes_per_pair": n_fix, "episodes": fixed_eps}}
    rate = ada["episodes"] / max(ada["wall_time_s"], 1e-9)
    if args.fixed_measure_max is not None and fixed_eps > args.fixed_measure_max:
        row["fixed"].update(wall_time_s=round(fixed_eps / rate, 1), estimated=True)
    else:
        print(f"target {target:g}: fixed, {n_fix} episodes per pair", flush=True)
        fix = certify_pairs(policy, gains, plan_fixed(n_fix, target, level, m),
                                 **{**kw, "seed": args.seed + 1})
        row["fixed"].update(wall_time_s=fix["wall_time_s"], estimated=False,
                            where=_where(fix))
        differ = [(a, f) for a, f in zip(ada["pairs"], fix["pairs"])
                  if a["decision"] != f["decision"]]
        names = list(gains)
        row["differ"] = [{**{k: a[k] for k in names}, "adaptive": a["decision"],
                          "fixed": f["decision"], "adaptive_failures":
                          f"{a['failure_count']}/{a['episodes']}",
                          "fixed_failures": f"{f['failure_count']}/{f['episodes']}"}
                         for a, f in differ]
    return row


def _saving(row: dict) -> str:
    """Where the adaptive design saves (or spends more) episodes against the fixed design, by
    the decision the adaptive design reached: the fixed design gives every pair ``N``."""
    n_fix, where = row["fixed"]["episodes_per_pair"], row["adaptive"]["where"]
    sizes = row["plan"]["sizes"]
    parts = []
    for word in ("certified", "refuted", "undecided"):
        w = where[word]
        if not w["pairs"]:
            continue
        fixed = w["pairs"] * n_fix
        parts.append(f"{w['pairs']} {word}: {w['episodes']} vs {fixed} "
                     f"({w['episodes'] - fixed:+d})")
    return (f"target {row['target']:g}: adaptive minus fixed episodes by the adaptive decision: "
            + "; ".join(parts) + f". A certified pair needs the last look's n_R = {sizes[-1]} "
            f"(> N = {n_fix}: the last look spends only part of the pair's error), so the "
            "saving is on the pairs refuted before it.")


def _table(rows: list[dict]) -> str:
    head = ("| target | design | episodes | wall (s) | certified / refuted / undecided | "
            "episodes on certified / refuted / undecided pairs |\n|---|---|---|---|---|---|\n")
    body = ""
    for r in rows:
        for design in ("adaptive", "fixed"):
            d = r[design]
            w = d.get("where")
            dec = (f"{w['certified']['pairs']} / {w['refuted']['pairs']} / "
                   f"{w['undecided']['pairs']}" if w else "not run")
            eps = (f"{w['certified']['episodes']} / {w['refuted']['episodes']} / "
                   f"{w['undecided']['episodes']}" if w else "-")
            wall = f"{d['wall_time_s']:.1f}" + (" est." if d.get("estimated") else "")
            name = design if design == "adaptive" else f"fixed (N = {d['episodes_per_pair']})"
            body += (f"| {r['target']:g} | {name} | {d['episodes']} | {wall} | {dec} | "
                     f"{eps} |\n")
    return head + body


def _machine() -> str:
    """CPU model, cores and torch threads of this machine."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (f"{model}, {os.cpu_count()} cores, {torch.get_num_threads()} torch thread(s), "
            f"torch {torch.__version__}")


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", default="/tmp/cert_results/policy.pt")
    ap.add_argument("--targets", type=float, nargs="+", default=[1e-2, 1e-3, 1e-4])
    ap.add_argument("--rounds", type=int, default=None,
                    help="planned looks (default: conf/sweep.yaml's confidence.rounds)")
    ap.add_argument("--first", type=int, default=None,
                    help="episodes per pair in the first round (confidence.first_round)")
    ap.add_argument("--final-share", type=float, default=None,
                    help="share of the error spent at the last look (confidence.final_share)")
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--block-envs", type=int, default=DEFAULT_BLOCK_ENVS)
    ap.add_argument("--workers", type=int, default=0, help="worker processes (0: one per core)")
    ap.add_argument("--compile", action="store_true", help="the compiled env step")
    ap.add_argument("--fixed-measure-max", type=int, default=None,
                    help="estimate (not run) a fixed design of more episodes than this")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    for t in args.targets:
        if not 0.0 < t < 1.0:
            ap.error(f"--targets: {t} is not in (0, 1)")
    if not Path(args.policy).is_file():
        ap.error(f"--policy {args.policy}: no such file (train one: python -m cascade_rl.main "
                 "--results /tmp/cert_results)")
    torch.set_num_threads(1)
    cfg = compose_settings("sweep", [f"policy={args.policy}"])
    conf = cfg.confidence
    args.rounds = conf.rounds if args.rounds is None else args.rounds
    args.first = conf.first_round if args.first is None else args.first
    args.final_share = conf.final_share if args.final_share is None else args.final_share
    policy = load_eval_policy(args.policy, "cpu", env=cfg.env)
    t0 = time.perf_counter()
    # untimed warm-up: the first rollout's one-off costs
    gains = grid_pairs(cfg.grid)
    certify_pairs(policy, gains, plan_fixed(1, 0.5, 0.5, len(gains["omega_n"])), env=cfg.env,
                  inner_loop=cfg.inner_loop, compile=args.compile, workers=1)
    rows = [run_target(policy, cfg, t, args) for t in args.targets]
    text = _table(rows) + "\n" + "\n".join(_saving(r) for r in rows) + "\n"
    for r in rows:
        for d in r.get("differ", []):
            text += (f"\ntarget {r['target']:g}: decisions differ at {d}")
    text += (f"\n\n{len(rows)} target(s) in {time.perf_counter() - t0:.0f} s on {_machine()} "
             f"({time.strftime('%Y-%m-%d', time.gmtime())}); command: python "
             f"benchmarks/adaptive_certification.py {' '.join(argv or sys.argv[1:])}\n")
    print(text)
    if args.out is not None:
        atomic_write_text(text, args.out / "adaptive_certification.md")
        atomic_write_json({"rows": rows, "args": {k: str(v) for k, v in vars(args).items()}},
                          args.out / "adaptive_certification.json")
    return rows


if __name__ == "__main__":
    main()
