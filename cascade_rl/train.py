"""``python -m cascade_rl.train``: PPO-Lagrangian on a plant's reduced-order model.

    python -m cascade_rl.train [group=option ...] [key=value ...]

Writes ``checkpoint.pt``, the policy (``output``) and ``metrics.json`` in the Hydra run dir
(:func:`cascade_rl.training.run.run`); ``resume=true`` continues a killed run.
"""

from __future__ import annotations

from pathlib import Path

from cascade_rl import cli
from cascade_rl.config.schema import TrainConfig
from cascade_rl.training.certified import check_certifiable
from cascade_rl.training.run import check_inputs, run, start


def _train(settings: TrainConfig, run_dir: Path) -> None:
    with cli.error_boundary():  # inputs first: the networks' spec, the checkpoint
        check_certifiable(settings)
        trainer = None if settings.safety.target_delta is not None else start(settings, run_dir)
    run(settings, run_dir, trainer)


def _check(settings: TrainConfig, run_dir: Path | None) -> None:
    check_certifiable(settings)
    check_inputs(settings, run_dir)


command = cli.Command("train", _train, _check)
main, run_from_config = command.main, command.run_from_config

if __name__ == "__main__":
    main()
