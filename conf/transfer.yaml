# python -m cascade_rl.transfer policy=PATH inner_loop.omega_n=6 inner_loop.zeta=0.5 [key=value ...]
# One gain pair on the closed-loop full-order env, with the Theorem-1 terms; writes transfer.json
# in the run dir. Multirun (one job per pair; aggregate with `python -m cascade_rl.report DIR`):
#   python -m cascade_rl.transfer -m policy=PATH inner_loop.omega_n=2,6 inner_loop.zeta=0.2,0.5
#
defaults:
  - transfer_schema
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
    dir: outputs/transfer/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/transfer/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${cascade_gains:${env.plant},${inner_loop}}
  job:
    name: transfer
    chdir: false
