# @package eval
# eval=default on the DC motor: the mean final distance criterion only (no in-goal fraction).
min_in_goal: 0.0
