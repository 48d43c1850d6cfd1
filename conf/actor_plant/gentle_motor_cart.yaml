# @package actor
# actor=gentle on the motor cart (picked by conf/train.yaml's `actor_plant: ${actor}_${env}`):
# gentle's [dF, theta*] bounds are the quadrotor's; the cart's [f*] keeps its env bound.
output_bound: null
