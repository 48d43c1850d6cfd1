# @package actor
# actor=gentle_brake on the motor cart (picked by conf/train.yaml's `actor_plant: ${actor}_${env}`):
# its [dF, theta*] bounds are the quadrotor's; the cart's [f*] keeps its env bound.
output_bound: null
output_low: null
