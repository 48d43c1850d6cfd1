"""The D_max table and figure of ``docs/certify.md``.

    python docs/figures/certify/make_figures.py --run \\
        --policy unconstrained=results/policy.pt --policy 0.08=PATH --policy 0.05=PATH

``--run`` runs ``python -m cascade_rl.sweep`` (the paper's grid, N = 100) for every policy at
every noise level (``--noise``, default 0 0.1 0.5 2 5 10) into ``--work`` (one ``sweep.json``
each); without it the sweeps already in ``--work`` are read. It also measures each policy's
reference variation D on the reduced model (noise-free, the 100 evaluation initial conditions).
Writes ``dmax_table.json``, ``dmax_table.csv``, ``dmax_table.md`` and ``dmax_bound.png`` beside
this file.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]


def reduced_d(policy: str) -> float:
    """Mean ``sum_t |theta*_t - theta*_{t-1}|`` of the deterministic policy on the reduced model."""
    from cascade_rl.evaluation.rollout import (
        episode_figures,
        evaluation_initial_states,
        rollout_records,
    )
    from cascade_rl.plants import get_plant
    from cascade_rl.plants.quadrotor import QuadrotorEnvConfig
    from cascade_rl.policy.file import load_eval_policy

    plant = get_plant("quadrotor")
    env = plant.make_reduced_env(QuadrotorEnvConfig(), 100, cost_margin=0.0, seed=2024)
    ro = rollout_records(env, load_eval_policy(policy), evaluation_initial_states(plant, 100),
                         plant=plant)
    return float(episode_figures(ro, plant)["reference_variation"].mean())


def transfer_term(row: dict, route: str) -> float:
    """``L/(1-alpha)(e0 + beta D)`` of a grid row (inf where not defined)."""
    keys = {"analytic": ("L_P", "alpha", "beta", "e0_P"),
            "fitted": ("L", "alpha_fit", "beta_fit", "e0")}[route]
    L, a, b, e0 = (row.get(k) for k in keys)
    if None in (L, a, b, e0, row.get("D")) or a >= 1:
        return math.inf
    if route == "analytic" and row.get("control_saturated"):
        return math.inf
    return L / (1 - a) * (e0 + b * row["D"])


def summarize(doc: dict) -> dict:
    grid = doc["grid"]
    fails = [r["failure_probability"] for r in grid]
    out = {"noise_std": doc["settings"]["noise_std"],
           "reduced_failure": doc["reduced"]["failure_probability"],
           "reduced_return": doc["reduced"]["return"],
           "full_failure_mean": sum(fails) / len(fails), "full_failure_max": max(fails),
           "pairs_failing": sum(f > 0 for f in fails), "num_pairs": len(grid),
           "closed_loop_D_mean": sum(r["D"] for r in grid if r["D"] is not None) / len(grid)}
    for route, key in (("analytic", "bound"), ("fitted", "bound_fit")):
        vals = [r[key] for r in grid if r[key] is not None]
        out[f"{route}_pairs_informative"] = len(vals)
        out[f"{route}_bound_max"] = max(vals) if vals else None
        best = max(grid, key=lambda r: r[key] if r[key] is not None else -math.inf)
        out[f"{route}_bound_max_measured_safe"] = best["safe_probability"] if vals else None
        terms = [transfer_term(r, route) for r in grid]
        out[f"{route}_transfer_term_min"] = min(terms) if min(terms) < math.inf else None
        t_mean = [t for t in terms if t < math.inf]
        out[f"{route}_transfer_term_median"] = sorted(t_mean)[len(t_mean) // 2] if t_mean else None
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--policy", action="append", required=True, help="LABEL=PATH")
    ap.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.1, 0.5, 2.0, 5.0, 10.0])
    ap.add_argument("--work", default="/tmp/certify_sweeps")
    ap.add_argument("--run", action="store_true")
    args = ap.parse_args(argv)
    work = Path(args.work)
    policies = dict(p.split("=", 1) for p in args.policy)
    rows = []
    for label, path in policies.items():
        d_red = reduced_d(path)
        for s in args.noise:
            out = work / label / f"sweep_noise{s:g}.json"
            if args.run:
                subprocess.run([sys.executable, "-m", "cascade_rl.sweep", f"policy={path}",
                                f"env.noise_std={s}", f"output={out}",
                                f"hydra.run.dir={work / 'hydra'}"], check=True, cwd=ROOT,
                               stdout=subprocess.DEVNULL)
            row = {"policy": label, "policy_path": path, "D_reduced": d_red,
                   **summarize(json.loads(out.read_text()))}
            rows.append(row)
            print(row)
    (HERE / "dmax_table.json").write_text(json.dumps(rows, indent=2) + "\n")
    cols = list(rows[0])
    with open(HERE / "dmax_table.csv", "w", newline="") as f:
        w = csv.DictWriter(f, cols, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    write_markdown(rows)
    plot(rows)


def _f(v, fmt="{:.3g}"):
    return "–" if v is None else fmt.format(v)


def write_markdown(rows: list[dict]) -> None:
    lines = ["| policy (D_max) | D reduced (rad) | reduced return | noise_std | reduced p_fail "
             "| full-order p_fail mean / max (pairs failing of 99) | closed-loop D mean "
             "| min transfer term analytic / fitted | best bound analytic / fitted (its 1-p) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        best_a = _f(r["analytic_bound_max"])
        best_f = _f(r["fitted_bound_max"])
        safe = r["fitted_bound_max_measured_safe"] if r["fitted_bound_max"] is not None else None
        lines.append(
            f"| {r['policy']} | {r['D_reduced']:.3f} | {r['reduced_return']:.1f} | "
            f"{r['noise_std']:g} | {r['reduced_failure']:.2f} | {r['full_failure_mean']:.3f} / "
            f"{r['full_failure_max']:.2f} ({r['pairs_failing']}) | {r['closed_loop_D_mean']:.3f} | "
            f"{_f(r['analytic_transfer_term_min'])} / {_f(r['fitted_transfer_term_min'])} | "
            f"{best_a} / {best_f}{'' if safe is None else f' ({safe:.2f})'} |")
    (HERE / "dmax_table.md").write_text("\n".join(lines) + "\n")


def plot(rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(r["policy"] for r in rows))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3))
    # (a) D and the noise-free full-order failure per policy
    ax = axes[0]
    base = [next(r for r in rows if r["policy"] == lab and r["noise_std"] == 0) for lab in labels]
    x = range(len(labels))
    ax.bar([i - 0.2 for i in x], [b["D_reduced"] for b in base], 0.4, label="D, reduced model")
    ax.bar([i + 0.2 for i in x], [b["closed_loop_D_mean"] for b in base], 0.4,
           label="D, closed loop (grid mean)")
    ax.set_xticks(list(x), [f"D_max={lab}" if lab[0].isdigit() else lab for lab in labels])
    ax.set_ylabel("reference variation D (rad)")
    ax2 = ax.twinx()
    ax2.plot(list(x), [b["full_failure_mean"] for b in base], "ko-",
             label="full-order p_fail (grid mean)")
    ax2.plot(list(x), [b["full_failure_max"] for b in base], "rs-",
             label="full-order p_fail (grid max)")
    ax2.plot(list(x), [b["pairs_failing"] / b["num_pairs"] for b in base], "k^--",
             label="fraction of pairs with failures")
    ax2.set_ylim(0, 1.45)
    ax2.set_ylabel("probability / fraction")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.set_ylim(0, 1.45 * max(b["closed_loop_D_mean"] for b in base))
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper right", ncol=2)
    ax.set_title("(a) noise-free: D and full-order failure")
    # (b) the transfer term vs noise
    ax = axes[1]
    for i, lab in enumerate(labels):
        rs = [r for r in rows if r["policy"] == lab and r["noise_std"] > 0]
        s = [r["noise_std"] for r in rs]
        c = f"C{i}"
        ax.plot(s, [r["analytic_transfer_term_min"] or math.nan for r in rs], "--", color=c,
                marker="o", label=f"{lab}: analytic")
        ax.plot(s, [r["fitted_transfer_term_min"] or math.nan for r in rs], "-", color=c,
                marker="s", label=f"{lab}: fitted")
        ax.plot(s, [1 - max(0.025, r["reduced_failure"]) for r in rs], ":", color=c,
                label=f"{lab}: 1 - max(delta, reduced p_fail)")
    ax.axhline(1.0, color="grey", lw=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("velocity noise std (m/s per step)")
    ax.set_ylabel("min over grid of L/(1-alpha)(e0 + beta D)")
    ax.set_title("(b) transfer term: informative only below the dotted line")
    ax.legend(fontsize=6)
    # (c) best bound vs noise
    ax = axes[2]
    for i, lab in enumerate(labels):
        rs = [r for r in rows if r["policy"] == lab and r["noise_std"] > 0]
        s = [r["noise_std"] for r in rs]
        c = f"C{i}"
        ax.plot(s, [r["fitted_bound_max"] if r["fitted_bound_max"] is not None else 0.0
                    for r in rs], "-", color=c, marker="s", label=f"{lab}: best fitted bound")
        ax.plot(s, [r["analytic_bound_max"] if r["analytic_bound_max"] is not None else 0.0
                    for r in rs], "--", color=c, marker="o", label=f"{lab}: best analytic bound")
        ax.plot(s, [1 - r["full_failure_max"] for r in rs], ":", color=c,
                label=f"{lab}: measured min P(safe)")
    ax.set_xscale("log")
    ax.set_ylim(-0.02, 1)
    ax.set_xlabel("velocity noise std (m/s per step)")
    ax.set_ylabel("P(safe) lower bound (0 = vacuous)")
    ax.set_title("(c) best bound over the grid")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(HERE / "dmax_bound.png", dpi=110)


if __name__ == "__main__":
    main()
