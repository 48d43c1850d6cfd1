"""``python -m cascade_rl.train``: PPO-Lagrangian on a plant's reduced-order model.

    python -m cascade_rl.train [group=option ...] [key=value ...]

Writes ``checkpoint.pt``, the policy (``output``) and ``metrics.json`` in the Hydra run dir
(:func:`cascade_rl.training.run.run`), then ``summary.json`` (the run's summary and
``train_seconds``, the wall time of this process's training: building, training, writing);
``resume=true`` continues a killed run. A multirun over seeds (``-m seed=0,1,2``) is the per-seed
table's input (:mod:`cascade_rl.reporting.seeds`).
"""

from __future__ import annotations

import time
from pathlib import Path

from cascade_rl import cli
from cascade_rl.config import TrainConfig
from cascade_rl.io import atomic_write_json
from cascade_rl.reporting.seeds import SUMMARY_FILE
from cascade_rl.training.certified import check_certifiable
from cascade_rl.training.run import check_inputs, run, start


def _train(settings: TrainConfig, run_dir: Path) -> None:
    t0 = time.perf_counter()
    with cli.error_boundary():  # inputs first: the networks' spec, the checkpoint
        check_certifiable(settings)
        trainer = None if settings.safety.target_delta is not None else start(settings, run_dir)
    summary = run(settings, run_dir, trainer)
    atomic_write_json({**summary, "train_seconds": time.perf_counter() - t0},
                      run_dir / SUMMARY_FILE)


def _check(settings: TrainConfig, run_dir: Path | None) -> None:
    check_certifiable(settings)
    check_inputs(settings, run_dir)


command = cli.Command("train", _train, _check)
main, run_from_config = command.main, command.run_from_config

if __name__ == "__main__":
    main()
