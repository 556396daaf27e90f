"""Training-loop pieces: the reward pipeline (transforms, learners, placement, state), classifier schedule, RND and DDL
trainers, evaluation, checkpoints, metrics files, and the CNML fidelity measure
(``torchrl_mural.training.fidelity``)."""

from __future__ import annotations

from torchrl_mural.training.checkpoint import (
    buffer_digest,
    CheckpointError,
    has_checkpoint,
    latest_checkpoint,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    state_digest,
    set_rng_state,
)
from torchrl_mural.training.classifier_trainer import ClassifierTrainer, gather_features
from torchrl_mural.training.evaluation import evaluate_policy
from torchrl_mural.training.metrics_file import MetricsFile, read_metrics
from torchrl_mural.training.reward_learners import DistanceTrainer, RewardLearner, RNDTrainer
from torchrl_mural.training.sac_update import SAC_METRICS, SACUpdater
from torchrl_mural.training.reward_pipeline import PLACEMENTS, RewardPipeline, relabel_storage

__all__ = [
    "CheckpointError",
    "latest_checkpoint",
    "rng_state",
    "set_rng_state",
    "ClassifierTrainer",
    "MetricsFile",
    "read_metrics",
    "DistanceTrainer",
    "PLACEMENTS",
    "RewardLearner",
    "RewardPipeline",
    "SAC_METRICS",
    "SACUpdater",
    "relabel_storage",
    "RNDTrainer",
    "evaluate_policy",
    "gather_features",
    "has_checkpoint",
    "load_checkpoint",
    "save_checkpoint",
    "state_digest",
    "buffer_digest",
]
