# @package _global_
# The paper's task with no training margin (otherwise env/quadrotor.yaml).
defaults:
  - quadrotor
  - _self_
env:
  cost_margin: 0.0
