# Start episodes near a point strictly inside the safe part of the goal ball, then release.
# anchor null: the plant's own point (quadrotor [8.925, 0, 9, 0], motor_cart [0.8, 0]).
enabled: true
anchor: null
start_weight: 1.0
decay_iterations: 60
