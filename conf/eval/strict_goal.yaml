# "Trained" only once the deterministic policy ends inside the goal bonus ball on average.
goal_distance: 0.1
min_in_goal: 0.0
