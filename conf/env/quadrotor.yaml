# @package _global_
# The planar quadrotor (docs/spec.md §1-§3): plant, task, PD pitch loop + reference-rate filter,
# and the gain grid of the sweep (the paper's 11 x 9). The env and inner_loop values are the
# schemas' (cascade_rl/plants/quadrotor/config.py); this file sets the training margin and the grid.
defaults:
  - /plant_defaults/quadrotor
  - _self_
env:
  # training-only tightening of p_x <= 9 (m); env=quadrotor_paper: none
  cost_margin: 0.05
grid:
  omega_n: [2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0]
  zeta: [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
