# python -m cascade_rl.ladder policy=PATH [levels=...] [key=value ...]
# The sweep's certificate (its statement: confidence.*, eval.num_initial_states) at each
# mismatch level of `levels` (default: cascade_rl.config.mismatch.DEFAULT_LADDER); writes
# ladder.json, ladder.md, ladder.png and levels/<k>_<name>.json in the run dir
# (docs/mismatch.md).
defaults:
  - ladder_schema
  - env: quadrotor_paper
  - logger: none
  - _self_

# Every value is the schema's (cascade_rl/config/evaluation_commands.py, docs/configuration.md).

hydra:
  callbacks:
    failed_jobs:
      _target_: cascade_rl.cli.FailedJobs
  run:
    dir: outputs/ladder/${now:%Y-%m-%d_%H-%M-%S}
  job:
    name: ladder
    chdir: false
