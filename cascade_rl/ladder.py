"""``python -m cascade_rl.ladder``: the certified region against a ladder of mismatch levels.

    python -m cascade_rl.ladder policy=results/policy.pt
    python -m cascade_rl.ladder policy=results/policy.pt grid.omega_n=[2,6] \\
        eval.num_initial_states=100

Certifies the gain grid (the sweep's statement: ``confidence``, jointly over the pairs by
default) once per level of ``levels`` (each a mismatch distribution in the language of
``mismatch=``, ``docs/mismatch.md``; the default ladder :data:`DEFAULT_LADDER`: mass and
inertia ±10/20/30 %, lag 20/40 ms, measurement noise 0.01/0.02, a one-step delay, the default
mismatch ``flight`` and a severe one), each level from the same initial conditions and the same
underlying draws (a component with the same support draws the same values at every level), and
writes in the run dir:

* ``levels/<k>_<name>.json``: each level's ``sweep.json``;
* ``ladder.json``: per level its distribution, the certified pairs and the failure counts;
* ``ladder.md``: the table (certified pairs per level, the pairs lost against the nominal);
* ``ladder.png``: the picture: certified pairs per level (bars), one small certified map per
  level, and in how many levels each pair stays certified (the machine, the date and the
  command in its footer).
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import platform
import sys
from pathlib import Path

from cascade_rl import cli
from cascade_rl.config.evaluation_commands import LadderConfig
from cascade_rl.config.mismatch import DEFAULT_LADDER
from cascade_rl.evaluation import jobs
from cascade_rl.io import atomic_write, atomic_write_json, atomic_write_text
from cascade_rl.plants import get_plant
from cascade_rl.plants.mismatch import resolve_mismatch
from cascade_rl.policy.file import load_eval_policy

__all__ = ["LadderConfig", "DEFAULT_LADDER", "run", "ladder_table", "plot_ladder",
           "machine_line"]


def machine_line() -> str:
    """This machine in one line: CPU, cores, memory, torch, threads."""
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        mem = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 2**30
        mem_text = f", {int(mem)} GiB"
    except (ValueError, OSError, AttributeError):
        mem_text = ""
    return (f"{cpu}, {os.cpu_count()} cores{mem_text}, torch {torch.__version__}, "
            f"{torch.get_num_threads()} torch thread(s)")


def run(settings: LadderConfig, run_dir: Path, policy, *, command: str | None = None) -> dict:
    """Certifies the grid at every level; writes the files of the module docstring."""
    run_dir = Path(run_dir)
    plant = get_plant(settings.env.plant)
    levels, docs = [], []
    for k, level in enumerate(settings.levels):
        dist = resolve_mismatch(plant, settings.env, level, f"levels[{k}]")
        cfg = dataclasses.replace(settings, mismatch=level, report=False,
                                  output=f"levels/{k:02d}_{level.name}.json")
        doc = jobs.sweep(cfg, run_dir, policy)
        rows = doc["grid"]
        cert = sum(bool(r.get("certified")) for r in rows)
        print(f"ladder: level {k} {dist.describe().split(';')[0]}: {cert} of {len(rows)} "
              f"pairs certified ({doc['settings']['wall_time_s']:.1f} s)")
        docs.append(doc)
        levels.append({"name": level.name, "mismatch": dist.as_dict(), "certified": cert,
                       "pairs": len(rows), "file": cfg.output})
    names = list(plant.gain_names)
    grid = [{**{g: r[g] for g in names},
             "certified": [bool(d["grid"][i].get("certified")) for d in docs],
             "failure_count": [d["grid"][i].get("failure_count") for d in docs],
             "failure_upper": [d["grid"][i].get("failure_upper") for d in docs]}
            for i, r in enumerate(docs[0]["grid"])]
    s0 = docs[0]["settings"]
    keep = ("gain_names", "labels", "confidence_level", "target_failure", "region",
            "correction", "pair_confidence_level", "design", "num_initial_states", "seed",
            "policy")
    doc = {"settings": {**{k: s0.get(k) for k in keep}, "machine": machine_line(),
                        "date": datetime.date.today().isoformat(),
                        "command": command or "python -m cascade_rl.ladder"},
           "levels": levels, "grid": grid}
    atomic_write_json(doc, run_dir / settings.output)
    atomic_write_text(ladder_table(doc), run_dir / "ladder.md")
    plot_ladder(doc, run_dir / "ladder.png")
    print(ladder_table(doc))
    print(f"wrote {run_dir / settings.output}, {run_dir / 'ladder.md'}, "
          f"{run_dir / 'ladder.png'}")
    return doc


def _pair_text(row: dict, names) -> str:
    return "(" + ", ".join(f"{row[n]:g}" for n in names) + ")"


def ladder_table(doc: dict) -> str:
    """The Markdown table of a ladder: per level its distribution, the certified pairs and the
    pairs it loses (and gains) against the first level."""
    names = doc["settings"]["gain_names"]
    s = doc["settings"]
    head = (f"Certified pairs (failure <= {s['target_failure']:g}, {s['region']} at "
            f"{s['confidence_level']:.0%}, {s['num_initial_states']} episodes per pair, "
            f"design {s['design']}) per mismatch level; 'lost' and 'gained' against level 0.")
    lines = [head, "", "| level | distribution | certified | lost | gained |",
             "| --- | --- | --- | --- | --- |"]
    for k, level in enumerate(doc["levels"]):
        lost = [_pair_text(r, names) for r in doc["grid"]
                if r["certified"][0] and not r["certified"][k]]
        gained = [_pair_text(r, names) for r in doc["grid"]
                  if not r["certified"][0] and r["certified"][k]]
        desc = level["mismatch"]["description"].split(";")[0].split(": ", 1)[-1]
        lines.append(f"| {k}: {level['name']} | {desc} | {level['certified']} / "
                     f"{level['pairs']} | {' '.join(lost) or '-'} | "
                     f"{' '.join(gained) or '-'} |")
    return "\n".join(lines) + "\n"


def plot_ladder(doc: dict, path: str | Path) -> Path:
    """The ladder's picture: certified pairs per level, a certified map per level (green:
    certified; red: not, darker with more failures), and the number of levels at which each
    pair is certified; the machine, date and command in the footer."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import ListedColormap

    s, levels, grid = doc["settings"], doc["levels"], doc["grid"]
    g1, g2 = s["gain_names"]
    xs = sorted({r[g1] for r in grid})
    ys = sorted({r[g2] for r in grid})
    n_lv = len(levels)
    cols = 4
    rows_maps = -(-(n_lv + 1) // cols)
    fig = plt.figure(figsize=(4.0 * cols, 2.2 + 3.0 * rows_maps + 0.6), constrained_layout=True)
    sub = fig.subfigures(3, 1, height_ratios=[2.2, 3.0 * rows_maps, 0.3])
    ax = sub[0].subplots()
    counts = [lv["certified"] for lv in levels]
    ax.barh(range(n_lv), counts, color=["tab:green" if c == counts[0] else "tab:olive"
                                         for c in counts])
    for k, c in enumerate(counts):
        ax.text(c + 0.5, k, f"{c}", va="center", fontsize=8)
    ax.set_yticks(range(n_lv), [f"{k}: {lv['name']}" for k, lv in enumerate(levels)],
                  fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, max(lv["pairs"] for lv in levels) * 1.08)
    ax.set_xlabel(f"certified pairs of {levels[0]['pairs']} (failure <= "
                  f"{s['target_failure']:g}, {s['region']} at {s['confidence_level']:.0%}, "
                  f"{s['num_initial_states']} episodes per pair)")
    ax.set_title("certified region against the mismatch level (each episode's plant drawn "
                 "i.i.d. from the level's distribution)", fontsize=10)
    axes = np.atleast_2d(sub[1].subplots(rows_maps, cols, squeeze=False))
    cmap = ListedColormap(["#2ca02c", "#fcbba1", "#fb6a4a", "#a50f15"])
    for k in range(rows_maps * cols):
        a = axes[k // cols][k % cols]
        if k > n_lv:
            a.axis("off")
            continue
        img = np.full((len(ys), len(xs)), np.nan)
        for r in grid:
            i, j = ys.index(r[g2]), xs.index(r[g1])
            if k < n_lv:
                fc = r["failure_count"][k] or 0
                img[i, j] = 0 if r["certified"][k] else (1 if fc <= 5 else 2 if fc <= 50 else 3)
            else:
                img[i, j] = sum(r["certified"])
        if k < n_lv:
            a.imshow(img, origin="lower", cmap=cmap, vmin=-0.5, vmax=3.5, aspect="auto")
            desc = levels[k]["mismatch"]["description"].split(";")[0].split(": ", 1)[-1]
            import textwrap

            a.set_title(f"{k}: {levels[k]['name']} — {levels[k]['certified']} certified\n"
                        + textwrap.fill(desc, 48), fontsize=7)
        else:
            im = a.imshow(img, origin="lower", cmap="Greens", vmin=0, vmax=n_lv, aspect="auto")
            for r in grid:
                i, j = ys.index(r[g2]), xs.index(r[g1])
                a.text(j, i, f"{sum(r['certified'])}", ha="center", va="center", fontsize=6)
            a.set_title(f"levels at which each pair is certified (of {n_lv})", fontsize=7)
            fig.colorbar(im, ax=a, shrink=0.8)
        a.set_xticks(range(len(xs)), [f"{x:g}" for x in xs], fontsize=6)
        a.set_yticks(range(len(ys)), [f"{y:g}" for y in ys], fontsize=6)
        a.set_xlabel(g1, fontsize=7)
        a.set_ylabel(g2, fontsize=7)
    import textwrap

    foot = ("green: certified; red: not (light: <= 5 failures, mid: <= 50, dark: more) | "
            f"{s['machine']} | {s['date']} | {s['command']}")
    sub[2].text(0.0, 0.5, textwrap.fill(foot, 230), fontsize=7, ha="left", va="center")
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=100))
    plt.close(fig)
    return Path(path)


def _ladder(settings: LadderConfig, run_dir: Path) -> None:
    with cli.error_boundary():
        policy = load_eval_policy(settings.policy, settings.device, env=settings.env,
                                  tanh=settings.tanh)
    command = "python -m cascade_rl.ladder " + " ".join(
        a for a in sys.argv[1:] if not a.startswith(("hydra.", "++hydra.")))
    run(settings, run_dir, policy, command=command.strip())


command = cli.Command("ladder", _ladder)
main, run_from_config = command.main, command.run_from_config

if __name__ == "__main__":
    main()
