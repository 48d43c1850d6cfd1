"""Constrained-RL objectives: the Lagrange multiplier and the PPO-Lagrangian loss."""

from cascade_rl.objectives.lagrangian import LagrangeMultiplier
from cascade_rl.objectives.ppo_lagrangian import PPOLagrangianLoss

__all__ = ["LagrangeMultiplier", "PPOLagrangianLoss"]
