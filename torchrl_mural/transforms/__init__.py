"""Reward transforms: a success classifier's reward on an env, a collector postproc or a replay buffer."""
from __future__ import annotations

from torchrl_mural.transforms.classifier_reward import ClassifierRewardTransform, MetaNMLRewardTransform

__all__ = ["ClassifierRewardTransform", "MetaNMLRewardTransform"]
