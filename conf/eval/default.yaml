# The default (the train schema's values, cascade_rl/config/common.py EvalConfig and
# TrainConfig.eval): the evaluation set (docs/spec.md §6) and the "trained" criterion
# (docs/spec.md §4): p_fail <= delta on the reduced model, a mean final distance to the goal
# <= goal_distance (m) and at least min_in_goal (0.9) of the episodes ending inside the goal ball
# (radius goal_radius, the task's bonus radius).
