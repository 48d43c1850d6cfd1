# @package _global_
# The planar quadrotor (docs/spec.md §1-§3): plant, task, PD pitch loop + reference-rate filter,
# and the gain grid of the sweep (the paper's 11 x 9). cost_margin: training-only tightening of
# p_x <= 9 (m). Schemas: cascade_rl/plants/quadrotor/config.py.
env:
  plant: quadrotor
  num_envs: 64
  max_steps: 200
  dF_max: 5.0
  theta_max: 0.5
  noise_std: 0.0
  cost_margin: 0.05
# PD pitch loop: K_p = J omega_n^2, K_d = 2 J zeta omega_n; filter T_f = 0.1 s.
inner_loop:
  omega_n: 6.0
  zeta: 0.7
  time_constant: 0.1
  reset_mode: hold
  moment_max: 10.0
grid:
  omega_n: [2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0]
  zeta: [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
