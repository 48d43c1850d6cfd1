# wandb, offline (the train default: cascade_rl/config/common.py LoggerConfig; transfer/sweep/certify
# default to none).
backend: wandb
