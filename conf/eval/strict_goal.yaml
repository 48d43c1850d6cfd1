# "Trained" only once the deterministic policy ends inside the goal bonus ball on average.
num_initial_states: 100
seed: 2024
every: 5
goal_distance: 0.1
min_in_goal: 0.0
goal_radius: 0.1
