# The model's own parameters only: mass and pitch inertia each uniform within ±20 % of nominal
# (independently). The distribution of experiment=randomised's domain randomisation (the
# reduced model the policy trains on has no inner loop to lag, delay or measure).
name: mass_inertia
params:
  mass: 0.2
  inertia: 0.2
