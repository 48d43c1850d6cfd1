# The previous default criterion (and the paper-faithful one): p_fail <= delta and a mean final
# distance <= 0.25 m, no in-goal requirement (such a policy may park ~0.2 m short of the goal).
min_in_goal: 0.0
