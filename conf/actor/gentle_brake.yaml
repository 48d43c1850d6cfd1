# The default (the schema's values, cascade_rl/config/training.py PolicyConfig): the plant's own
# policy bound (actor.plant_bound), for the quadrotor a gentle approach with room to brake
# (docs/transfer.md): the policy's output is tanh-squashed into |dF| <= 5 N and -0.3 <= theta* <=
# 0.1 rad (QuadrotorPlant.task.policy_bound/policy_low; a positive pitch accelerates toward the
# wall at p_x = 9, a negative one brakes). The initial policy hovers (level pitch). The env keeps
# its bounds. A plant that declares no policy bound (the motor cart, a new plant) gets its env's.
