"""Speed control of the inspection robot: baselines, stable-baselines3 training and evaluation."""

from .baselines import ConstantSpeedPolicy, HeuristicParams, HeuristicPolicy, baseline_policies

__all__ = ["ConstantSpeedPolicy", "HeuristicParams", "HeuristicPolicy", "baseline_policies"]
