"""``python -m cascade_rl.sweep``: the whole gain grid as one batch of envs.

    python -m cascade_rl.sweep policy=results/policy.pt
    python -m cascade_rl.sweep policy=results/policy.pt grid.omega_n=[2,6] grid.zeta=[0.2,0.5] \\
        report=true
    python -m cascade_rl.sweep policy=results/policy.pt confidence.design=adaptive \\
        eval.num_initial_states=100 confidence.target_failure=1e-3
    python -m cascade_rl.sweep env=motor_cart policy=cart.pt grid.k_p=[0,1] report=true

Runs every pair of ``grid`` (the plant's, from ``conf/env/<plant>.yaml``; the quadrotor's is
the paper's 11 × 9) × the N evaluation initial conditions as one ``[G, N]`` batch
(:func:`cascade_rl.evaluation.jobs.sweep`, the code path of ``transfer``) and writes
``sweep.json`` (``docs/sweep.md`` has the schema); ``report=true`` also writes the table and
the heatmaps beside it and logs them with ``logger``. ``confidence.design=adaptive`` takes
the certificate columns from rounds of fresh initial conditions instead (a pair stops once
certified or refuted; ``docs/certify.md``), the other columns still from the N conditions.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from cascade_rl import cli
from cascade_rl.config import SweepConfig
from cascade_rl.evaluation import jobs
from cascade_rl.plants import get_plant
from cascade_rl.policy.file import load_eval_policy
from cascade_rl.reporting.console import (
    bound_summary,
    cost_margin_note,
    format_grid,
    region_summary,
)
from cascade_rl.reporting.heatmaps import vacuous_bound_note
from cascade_rl.reporting.report import build_report


def _sweep(settings: SweepConfig, run_dir: Path) -> None:
    with cli.error_boundary():
        policy = load_eval_policy(settings.policy, settings.device, env=settings.env,
                                  tanh=settings.tanh)
        jobs.preflight(settings, run_dir)
    run(settings, run_dir, policy)


def run(settings: SweepConfig, run_dir: Path, policy, *, echo_region: bool = True) -> dict:
    """The sweep with its console lines (the certified region unless ``echo_region`` is
    false: the main job prints it in its summary) and, with ``report=true``, its report."""
    plant = get_plant(settings.env.plant)
    note = cost_margin_note(settings.env, plant.labels.cost_text, "sweep")
    if note:
        print(note)
    doc = jobs.sweep(settings, run_dir, policy)
    s = doc["settings"]
    ada = s.get("certificate") or {}
    extra = (f" and the adaptive certificate's {ada['episodes']} episodes"
             if s.get("design") == "adaptive" and ada else "")
    print(f"sweep: {s['num_pairs']} pairs x {settings.eval.num_initial_states} initial "
          f"conditions x {settings.env.max_steps} steps{extra} in {s['wall_time_s']:.2f} s; "
          f"reduced model failure probability {doc['reduced']['failure_probability']:.3f}")
    print(format_grid(doc["grid"], "failure_probability", "failure probability"))
    if s["noise_std"] > 0:
        print(format_grid(doc["grid"], "bound_coupling",
                          f"coupling lower bound on P(safe) at {s['confidence_level']:g} "
                          "(- = vacuous)"))
    vacuous = all(r.get(k) is None for r in doc["grid"]
                  for k in ("bound", "bound_fit", "bound_coupling"))
    print(vacuous_bound_note(doc["grid"]) if vacuous else bound_summary(doc["grid"]))
    if echo_region:
        print(region_summary(s, doc["grid"]))
    path = Path(run_dir) / settings.output
    print(f"wrote {path}")
    if settings.report:
        build_report(path, path.parent, logger_cfg=settings.logger, config=asdict(settings),
                     echo=False)
    elif settings.logger.backend != "none":
        print(f"note: logger.backend={settings.logger.backend} logs the grid and the heatmaps "
              "only with report=true")
    return doc


command = cli.Command("sweep", _sweep)
main, run_from_config = command.main, command.run_from_config

if __name__ == "__main__":
    main()
