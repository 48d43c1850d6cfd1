"""``python -m cascade_rl.certify``: from a target deployed safety to the training constraint.

    python -m cascade_rl.certify policy=results/policy.pt inner_loop.omega_n=6 \\
        inner_loop.zeta=0.7 env.noise_std=5 target_delta=0.9
    python -m cascade_rl.certify policy=results/policy.pt \\
        'gains={omega_n: [2, 6, 12], zeta: [0.2, 0.7]}' env.noise_std=2

Measures the Theorem-1 terms of the policy at one gain pair (or the product ``gains``) and the
reduced-order ``delta_R`` that certifies ``target_delta`` (:mod:`cascade_rl.safety.certify`,
``docs/certify.md``); writes ``certify.json`` and ``certify.csv`` in the run dir. It also
prints the pairs' Monte-Carlo certificate (``confidence``: ``design=adaptive`` decides it in
rounds of fresh initial conditions, ``docs/certify.md``).
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from cascade_rl import cli
from cascade_rl.config import CertifyConfig
from cascade_rl.evaluation import jobs
from cascade_rl.plants import get_plant
from cascade_rl.policy.file import load_eval_policy
from cascade_rl.reporting.console import format_certify_table, region_summary
from cascade_rl.tracking import finish, log_metrics, make_logger


def _certify(settings: CertifyConfig, run_dir: Path) -> None:
    with cli.error_boundary():
        policy = load_eval_policy(settings.policy, settings.device, env=settings.env,
                                  tanh=settings.tanh)
        jobs.preflight(settings, run_dir)
    doc = jobs.certify(settings, run_dir, policy)
    logger = make_logger(settings.logger, run_dir, "certify",
                         {**asdict(settings), "settings": doc["settings"]})
    numbers = {}
    for route, s in doc["summary"].items():
        numbers[f"certify/{route}_feasible"] = float(s["feasible"])
        numbers[f"certify/{route}_certified"] = float(s["certified"])
        numbers[f"certify/{route}_feasible_pairs"] = float(s["feasible_pairs"])
        if s["delta_R"] is not None:
            numbers[f"certify/{route}_delta_R"] = float(s["delta_R"])
    log_metrics(logger, numbers, step=0)
    finish(logger)
    print(f"certify: {doc['settings']['num_pairs']} pair(s) x "
          f"{settings.eval.num_initial_states} initial conditions, noise_std "
          f"{settings.env.noise_std:g}, target full-order failure <= {settings.target_delta:g}; "
          f"reduced-model failure {doc['reduced'].get('reduced_failure_probability')}")
    print(format_certify_table(doc["pairs"], get_plant(settings.env.plant).gain_names))
    for m in doc["messages"]:
        print(m)
    print(region_summary(doc["settings"], doc["pairs"]))
    print(f"wrote {run_dir / settings.output} and {run_dir / settings.table}")


command = cli.Command("certify", _certify)
main, run_from_config = command.main, command.run_from_config

if __name__ == "__main__":
    main()
