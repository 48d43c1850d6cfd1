# @package shaping
# shaping=gentle_approach (the default) on the DC motor: off. The quadrotor's look-ahead cost
# needs a plant `wall` and its goal pull `goal_index` (cascade_rl.plants.CascadePlant); this
# example's own recipe trains without them.
lookahead: 0.0
goal_coeff: 0.0
