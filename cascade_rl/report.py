"""``python -m cascade_rl.report DIR``: table and heatmaps of a sweep or of a transfer multirun,
or the per-seed table of a training multirun.

    python -m cascade_rl.report outputs/sweep/2025-01-01_12-00-00
    python -m cascade_rl.report multirun/transfer/2025-01-01_12-00-00 --logger wandb
    python -m cascade_rl.report multirun/train/2025-01-01_12-00-00 --n 1000

``DIR`` holds ``sweep.json`` or ``*/transfer.json`` (or is one of those files); writes
``table.csv``, ``table.json`` and the heatmaps (a dir of a sharded sweep's jobs, ``*/sweep.json``
with ``settings.shard``, is first joined into ``DIR/sweep.json``:
:mod:`cascade_rl.evaluation.shards`) (:func:`cascade_rl.reporting.report.build_report`).
``--logger wandb|csv|tensorboard`` also logs them (wandb offline unless ``--mode online``).
A training multirun (``python -m cascade_rl.train -m seed=0,1,2``) gets the per-seed table
instead (``seeds.json``, ``seeds.md``; :mod:`cascade_rl.reporting.seeds`), each seed judged on
``--n`` initial conditions drawn with ``--eval-seed`` on the sweep config (``--sweep OVERRIDE``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cascade_rl import cli
from cascade_rl.config import LoggerConfig
from cascade_rl.config.checks import ConfigError
from cascade_rl.config.common import MAX_SEED
from cascade_rl.config.settings import compose_settings
from cascade_rl.evaluation.shards import find_shards, merge_sweeps
from cascade_rl.reporting import seeds
from cascade_rl.reporting.report import build_report


def main(argv: list[str] | None = None) -> int:
    """Returns the exit code (2 after one ``error: ...`` line when there is nothing to report)."""
    parser = argparse.ArgumentParser(
        prog="python -m cascade_rl.report",
        description="Table and heatmaps of a cascade_rl sweep or transfer multirun.")
    parser.add_argument("source", metavar="DIR",
                        help="a sweep dir (sweep.json), a multirun dir (*/transfer.json at any "
                             "depth), or one of those JSON files")
    parser.add_argument("--output", "-o", metavar="OUT",
                        help="where to write table.csv/json and the PNGs (default: DIR)")
    parser.add_argument("--logger", default="none",
                        choices=["none", "wandb", "csv", "tensorboard"],
                        help="tracking backend for the table and images (default: none)")
    parser.add_argument("--project", default="cascade_rl", help="wandb project")
    parser.add_argument("--mode", default="offline", choices=["offline", "online", "disabled"],
                        help="wandb mode (default offline; WANDB_MODE=online also makes it live)")
    parser.add_argument("--group", default=None,
                        help="wandb group (default: a multirun's own group, see docs/tracking.md)")
    table = parser.add_argument_group("a training multirun's per-seed table")
    table.add_argument("--n", type=int, default=1000,
                       help="initial conditions per judgement (default 1000)")
    table.add_argument("--eval-seed", type=int, default=99991,
                       help="seed of their draw, one no training uses (default 99991)")
    table.add_argument("--sweep", action="append", default=[], metavar="OVERRIDE",
                       help="Hydra override of the sweep config of the judgement (repeatable)")
    args = parser.parse_args(argv)
    cfg = LoggerConfig(backend=args.logger, project=args.project, mode=args.mode,
                       group=args.group)
    try:
        with cli.error_boundary():
            src = Path(args.source)
            out = Path(args.output) if args.output else (src if src.is_dir() else src.parent)
            cli.check_writable("--output", out, is_dir=True)
            if seeds.is_training_multirun(args.source):
                seeds.check_n(args.n)
                if not 0 <= args.eval_seed <= MAX_SEED:  # numpy's "expected non-negative ..."
                    raise ConfigError(f"invalid value --eval-seed={args.eval_seed}: allowed an "
                                      f"integer in [0, {MAX_SEED}]")
                if args.logger != "none":
                    raise ConfigError(f"invalid value --logger={args.logger}: a training "
                                      "multirun's per-seed table is written to files only "
                                      "(allowed: none)")
                seeds.report_seeds(args.source, compose_settings, args.output, n=args.n,
                                   eval_seed=args.eval_seed, sweep_overrides=args.sweep)
            else:
                for name in cli.REPORT_FILES:  # refused before any is written
                    cli.check_writable("--output", out / name)
                if src.is_dir() and not (src / "sweep.json").exists() and find_shards(src):
                    print(f"joined the shards into {merge_sweeps(src)}")
                build_report(args.source, args.output, logger_cfg=cfg)
    except cli.BadInput:
        return cli.EXIT_BAD_INPUT
    return 0


if __name__ == "__main__":
    sys.exit(main())
