# Start episodes near (8.925, 9), strictly inside the safe part of the goal ball, then release.
enabled: true
anchor: [8.925, 0.0, 9.0, 0.0]
start_weight: 1.0
decay_iterations: 60
