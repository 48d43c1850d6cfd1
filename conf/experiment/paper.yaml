# @package _global_
# The paper's values only (docs/training.md), stopped at its first "trained" iterate:
#   python -m cascade_rl.train experiment=paper
defaults:
  - override /algo: paper
  - override /lagrangian: dual_ascent
  - override /env: quadrotor_paper
  - override /actor: full_range
  - override /curriculum: none
  - override /shaping: none
  - override /eval: mean_distance

algo:
  early_stop: true
  iterations: 800
