# No training-only task shaping: the training reward and cost are the task's (with env.cost_margin).
lookahead: 0.0
goal_coeff: 0.0
