"""Reward transforms (one base, StateRewardTransform) on an env, a collector postproc or a replay buffer: a success
classifier's reward, a learned goal distance (DDL), exploration bonuses (counts, RND) that add to a reward, and the
env's own reward kept and added back; a privileged ground-truth distance reward for diagnosis."""

from __future__ import annotations

from torchrl_mural.transforms.bonus import CountBonusTransform, RNDBonusTransform, StateBonusTransform
from torchrl_mural.transforms.classifier_reward import ClassifierRewardTransform, MetaNMLRewardTransform
from torchrl_mural.transforms.distance_reward import GoalDistanceRewardTransform
from torchrl_mural.transforms.grid_cache import GridRewardCache
from torchrl_mural.transforms.env_reward import AddEnvRewardTransform, KeepEnvRewardTransform
from torchrl_mural.transforms.oracle_reward import OracleDistanceRewardTransform
from torchrl_mural.transforms.state_reward import StateRewardTransform

__all__ = [
    "AddEnvRewardTransform",
    "ClassifierRewardTransform",
    "CountBonusTransform",
    "GoalDistanceRewardTransform",
    "GridRewardCache",
    "KeepEnvRewardTransform",
    "MetaNMLRewardTransform",
    "OracleDistanceRewardTransform",
    "RNDBonusTransform",
    "StateBonusTransform",
    "StateRewardTransform",
]
