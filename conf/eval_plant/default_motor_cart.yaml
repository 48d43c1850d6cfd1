# @package eval
# eval=default on the motor cart (picked by conf/train.yaml's `eval_plant: ${eval}_${env}`):
# the cart's documented criterion, a mean final distance only (docs/motor_cart.md).
min_in_goal: 0.0
