"""Where each route of the transfer bound is non-vacuous, for policies trained under the noise.

For each noise level ``sigma`` of ``--sigmas``: train a policy with the default config under
that noise (``python -m cascade_rl.train env.noise_std=SIGMA seed=0 logger=none
progress=false hydra.run.dir=OUT/train_sSIGMA``; skipped when ``OUT/train_sSIGMA/policy.pt``
exists), then sweep the paper's grid with the same noise and ``--n`` initial conditions per
pair (``python -m cascade_rl.sweep policy=... env.noise_std=SIGMA
eval.num_initial_states=N hydra.run.dir=OUT/sweep_sSIGMA``; skipped when its ``sweep.json``
exists). ``--extra LABEL=POLICY@SIGMA`` sweeps another policy at another noise level
(``OUT/sweep_LABEL_sSIGMA``).

Per sweep, per route — ``analytic`` (``bound``), ``fitted`` (``bound_fit``), the exact-TV
coupling route A with its sampling error (``bound_tv``) and the likelihood-ratio coupling route
B (``bound_coupling``), docs/certify.md — the number of the 99 pairs with a non-vacuous bound,
the best bound and the gap ``MC lower - bound`` to the Clopper–Pearson lower bound of the
measured P(safe) (95 %) over the non-vacuous pairs (min / median; negative: the bound is above
the Monte-Carlo lower bound, see docs/certify.md), and the diagnostics that say why: the reduced
model's failure (and its upper bound), the smallest ``E sum_t TV_t`` and decoupling probability
over the grid, the median tracking error and mean ``D``.

Usage::

    python benchmarks/bound_table.py --out /tmp/bounds --sigmas 0.02 0.05 0.1
    python benchmarks/bound_table.py --out /tmp/bounds --sigmas 0.02 0.05 0.1 \\
        --extra default=results/policy.pt@0.5
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROUTES = (("analytic", "bound"), ("fitted", "bound_fit"), ("coupling A (TV)", "bound_tv"),
          ("coupling B (ratio)", "bound_coupling"))


def _env() -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT), WANDB_MODE="offline", OMP_NUM_THREADS="1")
    return env


def _run(cmd: list[str], log: Path) -> float:
    print("$", " ".join(cmd), flush=True)
    start = time.perf_counter()
    with open(log, "w") as f:
        subprocess.run(cmd, cwd=ROOT, env=_env(), stdout=f, stderr=subprocess.STDOUT, check=True)
    return time.perf_counter() - start


def train(out: Path, sigma: str) -> Path:
    run_dir = out / f"train_s{sigma}"
    policy = run_dir / "policy.pt"
    if not policy.exists():
        _run([sys.executable, "-m", "cascade_rl.train", f"env.noise_std={sigma}", "seed=0",
              "logger=none", "progress=false", f"hydra.run.dir={run_dir}"],
             out / f"train_s{sigma}.log")
    return policy


def sweep(policy: Path, sigma: str, run_dir: Path, n: int) -> dict:
    path = run_dir / "sweep.json"
    if not path.exists():
        _run([sys.executable, "-m", "cascade_rl.sweep", f"policy={policy}",
              f"env.noise_std={sigma}", f"eval.num_initial_states={n}",
              f"hydra.run.dir={run_dir}"], run_dir.parent / f"{run_dir.name}.log")
    return json.loads(path.read_text())


def _fmt(x, digits=3) -> str:
    return "–" if x is None else f"{x:.{digits}g}"


def summarise(label: str, doc: dict) -> dict:
    rows = [r for r in doc["grid"] if not r["diverged"]]
    red = doc["reduced"]
    out = {"policy": label, "noise_std": doc["settings"]["noise_std"],
           "n": doc["settings"]["num_initial_states"], "pairs": len(doc["grid"]),
           "reduced_failure": red["failure_probability"],
           "reduced_failure_upper": rows[0].get("reduced_failure_upper") if rows else None,
           "full_failure_mean": statistics.fmean(r["failure_probability"] for r in rows),
           "full_failure_max": max(r["failure_probability"] for r in rows),
           "median_tracking_error": statistics.median(r["tracking_error"] for r in rows),
           "mean_D": statistics.fmean(r["D"] for r in rows),
           "min_tv_sum": min((r["tv_sum"] for r in rows if r["tv_sum"] is not None),
                             default=None),
           "min_decoupling": min((r["decoupling"] for r in rows if r["decoupling"] is not None),
                                 default=None),
           "routes": {}}
    for name, key in ROUTES:
        ok = [r for r in rows if r.get(key) is not None]
        gaps = [(1.0 - r["failure_upper"]) - r[key] for r in ok]
        best = max(ok, key=lambda r: r[key], default=None)
        out["routes"][name] = {
            "non_vacuous": len(ok),
            "best": None if best is None else best[key],
            "best_pair": None if best is None else [best["omega_n"], best["zeta"]],
            "best_mc_lower": None if best is None else 1.0 - best["failure_upper"],
            "gap_min": min(gaps, default=None),
            "gap_median": statistics.median(gaps) if gaps else None,
            "above_mc_lower": sum(g < 0 for g in gaps),
        }
    return out


def markdown(rows: list[dict]) -> str:
    head = ("| policy | noise_std | reduced p_fail (upper) | full p_fail mean / max | "
            "median tracking error (rad) | mean D (rad) | min E sum TV | min P(decoupled) | "
            + " | ".join(f"{name}: pairs, best (MC lower), gap min / median"
                         for name, _ in ROUTES) + " |")
    lines = [head, "|" + " --- |" * (8 + len(ROUTES))]
    for s in rows:
        cells = [s["policy"], f"{s['noise_std']:g}",
                 f"{s['reduced_failure']:.3f} ({_fmt(s['reduced_failure_upper'])})",
                 f"{s['full_failure_mean']:.3f} / {s['full_failure_max']:.3f}",
                 f"{s['median_tracking_error']:.3g}", f"{s['mean_D']:.3g}",
                 _fmt(s["min_tv_sum"]), _fmt(s["min_decoupling"], 4)]
        for name, _ in ROUTES:
            r = s["routes"][name]
            if not r["non_vacuous"]:
                cells.append(f"0/{s['pairs']}")
            else:
                cells.append(f"{r['non_vacuous']}/{s['pairs']}, {r['best']:.3f} "
                             f"({r['best_mc_lower']:.3f}), {r['gap_min']:.3f} / "
                             f"{r['gap_median']:.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--sigmas", nargs="*", default=["0.02", "0.05", "0.1"])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--extra", nargs="*", default=[], help="LABEL=POLICY@SIGMA")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for sigma in args.sigmas:
        policy = train(args.out, sigma)
        doc = sweep(policy, sigma, args.out / f"sweep_s{sigma}", args.n)
        rows.append(summarise(f"trained at {sigma}", doc))
    for item in args.extra:
        label, rest = item.split("=", 1)
        policy, sigma = rest.rsplit("@", 1)
        doc = sweep(Path(policy).resolve(), sigma, args.out / f"sweep_{label}_s{sigma}", args.n)
        rows.append(summarise(label, doc))
    table = markdown(rows)
    print(table)
    (args.out / "bound_table.md").write_text(table + "\n")
    (args.out / "bound_table.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
