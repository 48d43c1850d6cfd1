backend: wandb
project: cascade_rl
mode: offline
group: null
