# python -m cascade_rl.train [group=option ...] [key=value ...]
defaults:
  - train_schema
  - env: quadrotor
  - actor: gentle_brake
  - optional actor_plant: ${actor}_${env}  # a plant's own take on the actor (actor_plant/)
  - algo: default
  - lagrangian: asymmetric
  - curriculum: goal_anchor
  - shaping: gentle_approach
  - optional shaping_plant: ${shaping}_${env}  # a plant's own take (shaping_plant/)
  - exploration: none
  - logger: wandb
  - eval: default
  - optional eval_plant: ${eval}_${env}  # a plant's own take (eval_plant/)
  - constraint: none
  - mismatch@domain_randomisation: none  # per-episode draws of the reduced model's params
  - _self_
  - experiment: null  # a preset of the above (experiment/: paper, previous_default)

# Every value is the schema's (cascade_rl/config/, docs/configuration.md); the groups above
# are presets of it.

hydra:
  callbacks:
    failed_jobs:
      _target_: cascade_rl.cli.FailedJobs
  run:
    dir: outputs/train/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    name: train
    chdir: false
