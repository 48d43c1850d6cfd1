# @package _global_
# The default recipe with domain randomisation (docs/mismatch.md): every training episode's
# reduced model draws its mass (and pitch inertia, which the reduced model does not use)
# uniformly within ±20 % of nominal at reset (conf/mismatch/mass_inertia.yaml):
#   python -m cascade_rl.train experiment=randomised
defaults:
  - override /mismatch@domain_randomisation: mass_inertia
