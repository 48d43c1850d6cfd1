# @package shaping
# shaping=gentle_approach on the motor cart (picked by conf/train.yaml's
# `shaping_plant: ${shaping}_${env}`): off, the cart's documented recipe (docs/motor_cart.md).
lookahead: 0.0
goal_coeff: 0.0
