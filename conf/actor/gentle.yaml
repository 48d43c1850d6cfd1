# A gentle outer loop (docs/spec.md §7): the policy's own output is tanh-squashed into
# |dF| <= 5 N, |theta*| <= 0.1 rad (the quadrotor's action [dF, theta*]); the env keeps its bounds.
output_bound: [5.0, 0.1]
