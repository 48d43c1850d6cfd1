"""``make run``: the main job end to end — train (default config), sweep the gain grid, report.

    python -m cascade_rl.main [--results DIR] [train overrides ...]

Leaves ``DIR/policy.pt``, ``DIR/sweep.json``, ``DIR/table.{csv,json}``, the three heatmaps
(``failure_heatmap.png``, ``tracking_error_heatmap.png``, ``bound_heatmap.png``) and the
training run under ``DIR/train/``; prints a one-screen summary. Extra arguments are Hydra
overrides of the training config (e.g. ``actor=full_range``).
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from cascade_rl import sweep as sweep_mod
from cascade_rl import train as train_mod
from cascade_rl.config import SweepConfig, TrainConfig, to_settings
from cascade_rl.report import build_report, format_grid

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def _compose(name: str, overrides: list[str]):
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        return compose(name, overrides=overrides)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description="train, sweep and report in one go")
    ap.add_argument("--results", default="results", help="output folder (default: results)")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of the training config")
    args = ap.parse_args(argv)
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    train_cfg = to_settings(_compose("train", args.overrides), TrainConfig)
    train_cfg.progress = False
    summary = train_mod.run(train_cfg, results / "train")
    shutil.copyfile(results / "train" / train_cfg.output, results / "policy.pt")
    t_train = time.perf_counter() - t0

    sweep_cfg = to_settings(_compose("sweep", [f"policy={results / 'policy.pt'}"]), SweepConfig)
    doc = sweep_mod.run(sweep_cfg, results)
    report = build_report(results / sweep_cfg.output, results)
    wall = time.perf_counter() - t0

    rows, red = doc["grid"], doc["reduced"]
    failing = [r for r in rows if r["failure_probability"] > 0]
    print("\n" + "=" * 78)
    print(f"cascade_rl main job: done in {wall / 60:.1f} min (training {t_train / 60:.1f} min)")
    print(f"  training: {summary['iterations']} iterations, {summary['frames'] / 1e6:.2f} M "
          f"env-steps, trained at iteration {summary['trained_at']}")
    print(f"  reduced model (100 ICs): failure probability {red['failure_probability']:.3f}, "
          f"mean final distance {summary.get('eval/final_distance', float('nan')):.3f} m")
    print(f"  full-order closed loop: {len(failing)} of {len(rows)} gain pairs with failures"
          + (f", max {max(r['failure_probability'] for r in rows):.2f}" if failing else ""))
    if failing:
        print(f"    failing pairs span omega_n <= {max(r['omega_n'] for r in failing):g}, "
              f"zeta in [{min(r['zeta'] for r in failing):g}, "
              f"{max(r['zeta'] for r in failing):g}]")
    print(format_grid(rows, "tracking_error", "tracking error (rad)"))
    print(f"  results in {results.resolve()}: "
          + ", ".join(sorted(["policy.pt", *(p.name for p in report['files'].values())])))
    print("=" * 78)
    return {"train": summary, "sweep": doc}


if __name__ == "__main__":
    main()
