# The policy may use the env's whole action range (the quadrotor's +-0.5 rad pitch), as in the paper.
plant_bound: false
