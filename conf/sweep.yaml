# python -m cascade_rl.sweep policy=PATH [grid.omega_n=[2,3,4]] [grid.zeta=[0.2,0.5]] [key=value ...]
# The whole gain grid x N initial conditions as one batch of envs; writes sweep.json (schema in
# docs/sweep.md) in the run dir (output=NAME is relative to it; an absolute path is kept).
# report=true also writes table.csv/table.json and the heatmaps beside it and logs them with
# the logger (logger.backend=wandb|csv|tensorboard). 1000 initial conditions per pair certify
# 0.01 jointly over the 99 pairs (Bonferroni needs >= 756 with no failure).
# The grid is the plant's (conf/env/<plant>.yaml: grid.<gain>); the true cost is evaluated
# (env.cost_margin ignored) and inner_loop's own gains are not used.
defaults:
  - sweep_schema
  - env: quadrotor_paper
  - logger: none
  - mismatch: none
  - _self_

# Every value is the schema's (cascade_rl/config/evaluation_commands.py, docs/configuration.md).

hydra:
  callbacks:
    failed_jobs:
      _target_: cascade_rl.cli.FailedJobs
  run:
    dir: outputs/sweep/${now:%Y-%m-%d_%H-%M-%S}
  job:
    name: sweep
    chdir: false
