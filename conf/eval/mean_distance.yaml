# The previous default criterion (and the paper-faithful one): p_fail <= delta and a mean final
# distance <= 0.25 m, no in-goal requirement (such a policy may park ~0.2 m short of the goal).
num_initial_states: 100
seed: 2024
every: 5
goal_distance: 0.25
min_in_goal: 0.0
goal_radius: 0.1
