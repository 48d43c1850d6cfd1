"""The issue-28 targets, timed: the whole paper grid decided at failure 1e-3 and 1e-4 (jointly
over the 99 pairs at 95 %, adaptive design) through the ``sweep`` CLI, on every core.

Runs, one after the other, ``python -m cascade_rl.sweep policy=P confidence.design=adaptive
eval.num_initial_states=100 confidence.target_failure=T`` for each target (a fresh process
each, so the times include start-up), then prints one line per target: wall time, episodes of
the certificate, certified / refuted / undecided pairs, and the workers used, and writes them
to ``OUT/strict_targets.json``.

Usage::

    python benchmarks/strict_targets.py --policy results/policy.pt --out /tmp/strict
    python benchmarks/strict_targets.py --policy P --targets 1e-3 --sweep workers=1
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_target(policy: str, target: float, out: Path, extra: list[str]) -> dict:
    run_dir = out / f"sweep_{target:g}"
    cmd = [sys.executable, "-m", "cascade_rl.sweep", f"policy={policy}",
           "confidence.design=adaptive", "eval.num_initial_states=100",
           f"confidence.target_failure={target}", f"hydra.run.dir={run_dir}", *extra]
    print("$ " + " ".join(cmd[1:]), flush=True)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"},
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    (out / f"sweep_{target:g}.log").write_text(proc.stdout + proc.stderr)
    if proc.returncode != 0:
        raise SystemExit(f"the sweep at {target:g} failed ({proc.returncode}): "
                         f"{proc.stderr.strip().splitlines()[-1:]}")
    doc = json.loads((run_dir / "sweep.json").read_text())
    s, rows = doc["settings"], doc["grid"]
    return {"target": target, "wall_s": round(wall, 1), "sweep_wall_s": s["wall_time_s"],
            "episodes": s["certificate"]["episodes"],
            "certified": sum(bool(r["certified"]) for r in rows),
            "refuted": sum(bool(r["refuted"]) for r in rows),
            "undecided": sum(not r["certified"] and not r["refuted"] for r in rows),
            "workers": s.get("workers"), "command": " ".join(cmd[1:])}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default="results/policy.pt")
    ap.add_argument("--targets", type=float, nargs="+", default=[1e-3, 1e-4])
    ap.add_argument("--out", type=Path, default=Path("/tmp/strict_targets"))
    ap.add_argument("--sweep", action="append", default=[], metavar="OVERRIDE",
                    help="extra override of the sweep (repeatable), e.g. workers=1")
    args = ap.parse_args(argv)
    if not Path(args.policy).is_file():
        ap.error(f"--policy {args.policy}: no such file (make run writes results/policy.pt)")
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"# {platform.node()}: {os.cpu_count()} cores; {time.strftime('%Y-%m-%d %H:%M')}",
          flush=True)
    rows = []
    for t in args.targets:
        r = run_target(str(Path(args.policy).resolve()), t, args.out, args.sweep)
        rows.append(r)
        print(f"target {t:g}: {r['wall_s']:.1f} s wall ({r['sweep_wall_s']:.1f} s in the "
              f"sweep), {r['episodes']} certificate episodes, certified {r['certified']} / "
              f"refuted {r['refuted']} / undecided {r['undecided']} of 99, "
              f"{r['workers']} workers", flush=True)
    (args.out / "strict_targets.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
