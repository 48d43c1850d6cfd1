"""``make run``: the main job end to end — train (default config), sweep the gain grid, report.

    python -m cascade_rl.main [--results DIR] [--sweep OVERRIDE ...] [train overrides ...]

Leaves ``DIR/policy.pt``, ``DIR/sweep.json``, ``DIR/table.{csv,json}``, the heatmaps
(``certified_heatmap.png``, the main picture: the region certified jointly over the grid at
95 % by default, ``conf/sweep.yaml``'s ``confidence``; ``failure_heatmap.png``,
``tracking_error_heatmap.png``; ``bound_heatmap.png`` where some pair's bound is non-vacuous)
and the training run under ``DIR/train/``, its TensorBoard run under ``DIR/dashboard/<name>/``
(:mod:`cascade_rl.reporting.dashboard`); prints a one-screen summary with the certified region.
Extra arguments are Hydra
overrides of the training config (e.g. ``actor=full_range``); ``--sweep`` (repeatable) overrides
the sweep config (e.g. ``--sweep grid.omega_n=[2,6] --sweep eval.num_initial_states=16``).

Besides the nominal region, the main job certifies the region under the default mismatch
``--mismatch flight`` (``conf/mismatch/flight.yaml``: mass and inertia ±20 %, a 20 ms actuator
lag, 0.01 measurement noise; each episode's plant drawn with its initial condition,
``docs/mismatch.md``) with the same sweep settings, into ``DIR/mismatch/`` (its ``sweep.json``,
table and heatmaps), and prints both regions; ``--mismatch none`` skips it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from cascade_rl import cli
from cascade_rl import sweep as sweep_cmd
from cascade_rl.config.checks import ConfigError
from cascade_rl.config.settings import COMMANDS, compose_settings
from cascade_rl.evaluation import jobs
from cascade_rl.io import atomic_write
from cascade_rl.policy.file import load_eval_policy
from cascade_rl.reporting import dashboard
from cascade_rl.reporting.console import format_grid, region_summary
from cascade_rl.reporting.report import build_report
from cascade_rl.training.run import run as train
from cascade_rl.training.run import start


def main(argv: list[str] | None = None) -> dict:
    """Runs the main job; exits 2 after one ``error: ...`` line on a bad override."""
    ap = argparse.ArgumentParser(description="train, sweep and report in one go")
    ap.add_argument("--results", default="results", help="output folder (default: results)")
    ap.add_argument("--sweep", action="append", default=[], metavar="OVERRIDE",
                    help="Hydra override of the sweep config (repeatable), e.g. grid.omega_n=[2,6]")
    ap.add_argument("--mismatch", default="flight", metavar="OPTION",
                    help="the mismatch the region is also certified under (conf/mismatch/; "
                         "default: flight; none: the nominal region only)")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of the training config")
    args = ap.parse_intermixed_args(argv)
    results = Path(args.results)
    try:
        with cli.error_boundary():  # every input before any work
            cli.refuse_empty_grids(args.overrides, COMMANDS["train"])
            cli.refuse_empty_grids(args.sweep, COMMANDS["sweep"])
            train_cfg = compose_settings("train", args.overrides)  # progress: lines off a tty
            sweep_cfg = compose_settings("sweep", [f"policy={results / 'policy.pt'}",
                                                   *args.sweep])
            mismatch_cfg = None
            if args.mismatch != "none":
                mismatch_cfg = compose_settings("sweep", [
                    f"policy={results / 'policy.pt'}", *args.sweep,
                    f"mismatch={args.mismatch}", f"output={MISMATCH_DIR}/sweep.json"])
            if sweep_cfg.env.plant != train_cfg.env.plant:  # the policy would not fit
                raise ConfigError(
                    f"invalid config value --sweep env.plant={sweep_cfg.env.plant!r}: the sweep "
                    f"runs the trained policy, so it needs the training's plant "
                    f"{train_cfg.env.plant!r} (e.g. --sweep env={train_cfg.env.plant})")
            cli.check_writable("--results", results, is_dir=True)
            check_main_outputs(results, train_cfg, sweep_cfg, mismatch_cfg)  # before training
            trainer = start(train_cfg, results / "train")
    except cli.BadInput:
        sys.exit(cli.EXIT_BAD_INPUT)
    try:
        with cli.error_boundary():  # a full disk or a folder in the way: one line, exit 2
            return _main_job(args, results, train_cfg, sweep_cfg, trainer, mismatch_cfg)
    except cli.BadInput:
        sys.exit(cli.EXIT_BAD_INPUT)


#: Where the region under the declared mismatch goes (below ``--results``).
MISMATCH_DIR = "mismatch"


def check_main_outputs(results: Path, train_cfg, sweep_cfg, mismatch_cfg=None) -> None:
    """Every file the main job writes can be written (none is a folder, a file on the way or
    in a read-only folder): the training's in ``results/train``, ``results/policy.pt``, the
    sweep's ``output`` and the report's files beside it. Nothing is created.

    Raises:
        ConfigError: naming the key (``--results`` for the main job's own files) and the path.
    """
    cli.check_no_links(results, [results / "train", results / "dashboard"], "--results")
    cli.check_outputs(train_cfg, results / "train")
    cli.check_writable("--results", results / "policy.pt")
    for cfg in (sweep_cfg, mismatch_cfg):  # the nominal region's and the mismatch's
        if cfg is not None:
            cli.check_outputs(cfg, results, "--sweep ")
            for name in cli.REPORT_FILES:
                cli.check_writable("--results", (results / cfg.output).parent / name)


def _main_job(args, results: Path, train_cfg, sweep_cfg, trainer, mismatch_cfg=None) -> dict:
    """Train, sweep, report and the summary (the inputs are checked)."""
    results.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    summary = train(train_cfg, results / "train", trainer)
    policy_bytes = (results / "train" / train_cfg.output).read_bytes()
    atomic_write(results / "policy.pt", lambda f: f.write(policy_bytes))
    t_train = time.perf_counter() - t0

    policy = load_eval_policy(results / "policy.pt", sweep_cfg.device, tanh=sweep_cfg.tanh)
    doc = sweep_cmd.run(sweep_cfg, results, policy, echo_region=False)
    report = build_report(results / sweep_cfg.output, results, echo=False)
    mismatched = None
    if mismatch_cfg is not None:  # the same policy, the same sweep, each episode's plant drawn
        mismatched = jobs.sweep(mismatch_cfg, results, policy)
        build_report(results / mismatch_cfg.output, results / MISMATCH_DIR, echo=False)
    board = dashboard.log_main_job(results, args.overrides, args.sweep, report=report,
                                   configs={"train": train_cfg, "sweep": sweep_cfg},
                                   metrics=results / "train" / "metrics.json", summary=summary)
    wall = time.perf_counter() - t0

    rows, red = doc["grid"], doc["reduced"]
    failing = [r for r in rows if r["failure_probability"] > 0]
    print("\n" + "=" * 78)
    print(f"cascade_rl main job: done in {wall / 60:.1f} min (training {t_train / 60:.1f} min)")
    print(f"  training: {summary['iterations']} iterations, {summary['frames'] / 1e6:.2f} M "
          f"env-steps, trained at iteration {summary['trained_at']}")
    print(f"  reduced model ({sweep_cfg.eval.num_initial_states} ICs): failure probability "
          f"{red['failure_probability']:.3f}, "
          f"mean final distance {summary.get('eval/final_distance', float('nan')):.3f} m")
    print(f"  full-order closed loop: {len(failing)} of {len(rows)} gain pairs with failures"
          + (f", max {max(r['failure_probability'] for r in rows):.2f}" if failing else ""))
    if failing:
        g1, g2 = doc["settings"]["gain_names"]
        print(f"    failing pairs span {g1} <= {max(r[g1] for r in failing):g}, "
              f"{g2} in [{min(r[g2] for r in failing):g}, {max(r[g2] for r in failing):g}]")
    if mismatched is not None:
        print("  on the nominal plant:")
    print("  " + region_summary(doc["settings"], rows).replace("\n", "\n  "))
    if mismatched is not None:
        print(f"  under the declared mismatch (--mismatch {args.mismatch}):")
        print("  " + region_summary(mismatched["settings"], mismatched["grid"])
              .replace("\n", "\n  "))
    unit = doc["settings"].get("labels", {}).get("tracking_unit", "")
    print(format_grid(rows, "tracking_error", f"tracking error ({unit})" if unit
                      else "tracking error"))
    print(f"  results in {results.resolve()}: "
          + ", ".join(sorted(["policy.pt", *(p.name for p in report['files'].values())]))
          + (f"; under the mismatch: {MISMATCH_DIR}/" if mismatched is not None else ""))
    print(dashboard.how_to_look(board, results / "train"))
    print("=" * 78)
    return {"train": summary, "sweep": doc, "mismatch": mismatched, "dashboard": board}


def console_main() -> None:
    """The ``cascade-run`` console script (:func:`main`, its summary not used as exit status)."""
    main()


if __name__ == "__main__":
    main()
