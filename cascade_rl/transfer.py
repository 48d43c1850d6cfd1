"""``python -m cascade_rl.transfer``: one inner-loop gain pair, zero-shot, with its bound.

    python -m cascade_rl.transfer policy=results/policy.pt inner_loop.omega_n=6 inner_loop.zeta=0.5
    python -m cascade_rl.transfer -m policy=results/policy.pt inner_loop.omega_n=2,6 \\
        inner_loop.zeta=0.2,0.5      # one job (and one transfer.json) per pair
    python -m cascade_rl.transfer env=motor_cart policy=cart.pt inner_loop.k_p=1 inner_loop.k_i=8

Runs the policy unchanged on the plant's closed loop at the ``inner_loop`` gains and on the
reduced model (:func:`cascade_rl.evaluation.jobs.transfer`) and writes ``transfer.json``
(``{"settings", "result"}``) in the Hydra run dir; aggregate a multirun with
``python -m cascade_rl.report DIR``.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from cascade_rl import cli
from cascade_rl.config import TransferConfig
from cascade_rl.evaluation import jobs
from cascade_rl.plants import get_plant
from cascade_rl.policy.file import load_eval_policy
from cascade_rl.reporting.console import cost_margin_note, format_pair
from cascade_rl.tracking import finish, log_metrics, log_summary, make_logger


def _transfer(settings: TransferConfig, run_dir: Path) -> None:
    with cli.error_boundary():
        policy = load_eval_policy(settings.policy, settings.device, env=settings.env,
                                  tanh=settings.tanh)
    plant = get_plant(settings.env.plant)
    note = cost_margin_note(settings.env, plant.labels.cost_text, "transfer")
    if note:
        print(note)
    doc = jobs.transfer(settings, run_dir, policy)
    pair = doc["result"]
    gains = " ".join(f"{k}={pair[k]:g}" for k in plant.gain_names)
    logger = make_logger(settings.logger, run_dir, "transfer",
                         {**asdict(settings), "settings": doc["settings"]},
                         name=f"transfer {gains}")
    numbers = {f"transfer/{k}": float(v) for k, v in pair.items() if isinstance(v, (int, float))}
    log_metrics(logger, numbers, step=0)
    log_summary(logger, {f"transfer/{k}": v for k, v in pair.items()
                         if f"transfer/{k}" not in numbers})  # strings and nulls
    finish(logger)
    print("transfer", format_pair(pair, plant.gain_names, plant.labels.tracking_unit))
    print(f"wrote {run_dir / settings.output}")


command = cli.Command("transfer", _transfer)
main, run_from_config = command.main, command.run_from_config

if __name__ == "__main__":
    main()
