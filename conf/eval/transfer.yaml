# python -m cascade_rl.transfer policy=PATH inner_loop.omega_n=6 inner_loop.zeta=0.5 [key=value ...]
# One gain pair on the closed-loop full-order env, with the Theorem-1 terms; writes transfer.json
# in the run dir. Multirun (one job per pair; aggregate with `python -m cascade_rl.report DIR`):
#   python -m cascade_rl.transfer -m policy=PATH inner_loop.omega_n=2,6 inner_loop.zeta=0.2,0.5
#
# This config lives in its own folder, without config groups: in conf/ `policy` is the training
# config group, so `policy=PATH` would be read as a group choice there. The schema defaults are
# the paper's task (cost_margin 0), the PD loop of conf/inner_loop/pd.yaml and no logger; change
# them key by key: env.noise_std=0.05, env.max_steps=100, inner_loop.moment_max=..., and
# logger.backend=wandb (or csv/tensorboard).
# The transfer always evaluates the true cost 1{p_x > 9}: env.cost_margin is ignored. From env
# only the horizon (max_steps), the bounds (dF_max, theta_max) and noise_std are used.
defaults:
  - transfer_schema
  - _self_

policy: results/policy.pt
delta: 0.025
lyapunov_margin: 0.2
output: transfer.json
device: cpu
threads: 1
eval:
  num_initial_states: 100
  seed: 2024

hydra:
  run:
    dir: outputs/transfer/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/transfer/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_omega_n=${inner_loop.omega_n}_zeta=${inner_loop.zeta}
  job:
    chdir: false
