# Evaluation set (docs/spec.md §6) and the "trained" criterion (docs/spec.md §4): p_fail <= delta on the
# reduced model, a mean final distance to the goal <= goal_distance (m) and at least min_in_goal of
# the episodes ending inside the goal ball (radius goal_radius, the task's bonus radius).
num_initial_states: 100
seed: 2024
every: 5
goal_distance: 0.25
min_in_goal: 0.9
goal_radius: 0.1
