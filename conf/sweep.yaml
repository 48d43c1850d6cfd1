# python -m cascade_rl.sweep policy=PATH [omega_n=[2,3,4]] [zeta=[0.2,0.5]] [key=value ...]
# The whole gain grid x N initial conditions as one batch of envs; writes sweep.json (schema in
# docs/sweep.md) in the run dir (output=NAME is relative to it; an absolute path is kept).
# report=true also writes table.csv/table.json and the heatmaps beside it and logs them with
# the logger (logger.backend=wandb|csv|tensorboard).
# The true cost 1{p_x > 9} is evaluated (env.cost_margin ignored); inner_loop.omega_n/zeta are
# not used (the grid is omega_n x zeta).
defaults:
  - sweep_schema
  - env: quadrotor_paper
  - inner_loop: pd
  - logger: none
  - _self_

policy: results/policy.pt
omega_n: [2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0]
zeta: [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
# env=motor_cart sweeps its PI gains k_p x k_i instead (docs/motor_cart.md)
k_p: [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
k_i: [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0]
delta: 0.025
lyapunov_margin: 0.2
output: sweep.json
report: false
device: cpu
threads: 1
eval:
  num_initial_states: 100
  seed: 2024

hydra:
  run:
    dir: outputs/sweep/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
