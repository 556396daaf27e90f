"""Data utilities: reading model inputs from tensordicts, state discretization, the meta-batch sampler of meta-NML, trajectory pairs for DDL."""
from __future__ import annotations

from torchrl_mural.data.features import gather_features
from torchrl_mural.data.grid import GridDiscretizer
from torchrl_mural.data.meta_batch import MetaBatchSampler
from torchrl_mural.data.trajectory_pairs import sample_trajectory_pairs

__all__ = ["GridDiscretizer", "gather_features", "MetaBatchSampler", "sample_trajectory_pairs"]
