"""Training-loop pieces: classifier schedule, evaluation, checkpoints."""
from __future__ import annotations

from torchrl_mural.training.checkpoint import has_checkpoint, load_checkpoint, save_checkpoint
from torchrl_mural.training.classifier_trainer import ClassifierTrainer, gather_features
from torchrl_mural.training.evaluation import evaluate_policy

__all__ = [
    "ClassifierTrainer",
    "evaluate_policy",
    "gather_features",
    "has_checkpoint",
    "load_checkpoint",
    "save_checkpoint",
]
