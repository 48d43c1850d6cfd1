# python -m cascade_rl.certify policy=PATH inner_loop.omega_n=6 inner_loop.zeta=0.7 \
#     env.noise_std=2.0 target_delta=0.5 ['gains={omega_n: [2, 6], zeta: [0.2, 0.7]}'] [key=value ...]
# The Theorem-1 terms of the policy from rollouts at one gain pair (or the grid omega_n x zeta),
# its bound, and the reduced-order delta_R = target_delta - L/(1-alpha)(e0 + beta D) that a
# retrained policy (with the same e0, D) would need for a full-order failure <= target_delta.
# Writes certify.json and certify.csv in the run dir (docs/certify.md). noise_std is
# env.noise_std (both models); without noise L is infinite and no delta_R exists.
defaults:
  - certify_schema
  - env: quadrotor_paper
  - logger: none
  - mismatch: none
  - _self_

# Every value is the schema's (cascade_rl/config/evaluation_commands.py, docs/configuration.md).

hydra:
  callbacks:
    failed_jobs:
      _target_: cascade_rl.cli.FailedJobs
  run:
    dir: outputs/certify/${now:%Y-%m-%d_%H-%M-%S}
  job:
    name: certify
    chdir: false
