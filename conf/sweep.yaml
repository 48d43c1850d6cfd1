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

policy: results/policy.pt
delta: 0.025
lyapunov_margin: 0.2
output: sweep.json
report: false
device: cpu
threads: 1
eval:
  num_initial_states: 1000
  seed: 2024
# The Monte-Carlo certificate (docs/certify.md): a pair is certified when its exact upper
# confidence bound on failure is <= target_failure. region=joint: the certified set holds
# simultaneously over the pairs at `level` (Bonferroni), per_pair: each pair on its own.
# design=adaptive: rounds of fresh initial conditions, a pair stops once decided.
confidence:
  level: 0.95
  target_failure: 0.01
  region: joint
  design: fixed
  rounds: 6
  first_round: 100
  final_share: 0.9

hydra:
  callbacks:
    failed_jobs:
      _target_: cascade_rl.cli.FailedJobs
  run:
    dir: outputs/sweep/${now:%Y-%m-%d_%H-%M-%S}
  job:
    name: sweep
    chdir: false
