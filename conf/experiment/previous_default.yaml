# @package _global_
# The default before the look-ahead cost, the goal pull, the braking bound and the in-goal
# criterion (docs/transfer.md):
#   python -m cascade_rl.train experiment=previous_default
defaults:
  - override /actor: gentle
  - override /shaping: none
  - override /eval: mean_distance
