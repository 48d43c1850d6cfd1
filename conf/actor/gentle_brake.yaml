# The default (the schema's values, cascade_rl/config/training.py PolicyConfig): a gentle
# approach with room to brake (docs/transfer.md). The policy's own output is tanh-squashed into
# |dF| <= 5 N and -0.3 <= theta* <= 0.1 rad (the quadrotor's [dF, theta*]; a positive pitch
# accelerates toward the wall at p_x = 9, a negative one brakes): the approach stays as gentle as
# actor=gentle's, and an initial condition rushing at the wall can still stop on a slow inner
# loop. The initial policy hovers (level pitch). The env keeps its bounds.
