# Evaluation set (docs/spec.md §6) and the "trained" criterion (docs/spec.md §4): p_fail <= delta on the reduced
# model and a mean final distance to the goal <= goal_distance (m, our choice).
num_initial_states: 100
seed: 2024
every: 5
goal_distance: 0.25
