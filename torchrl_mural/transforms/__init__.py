"""Reward transforms on an env, a collector postproc or a replay buffer: a success classifier's reward, a learned
goal distance (DDL), and exploration bonuses (counts, RND) that add to a reward."""
from __future__ import annotations

from torchrl_mural.transforms.bonus import CountBonusTransform, RNDBonusTransform, StateBonusTransform
from torchrl_mural.transforms.classifier_reward import ClassifierRewardTransform, MetaNMLRewardTransform
from torchrl_mural.transforms.distance_reward import GoalDistanceRewardTransform

__all__ = [
    "ClassifierRewardTransform",
    "CountBonusTransform",
    "GoalDistanceRewardTransform",
    "MetaNMLRewardTransform",
    "RNDBonusTransform",
    "StateBonusTransform",
]
