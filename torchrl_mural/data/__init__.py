"""Data utilities: reading model inputs from tensordicts, state discretization, trajectory pairs for DDL, the
capped-count draw of negatives."""

from __future__ import annotations

from torchrl_mural.data.cell_sampling import capped_cell_indices
from torchrl_mural.data.features import gather_features
from torchrl_mural.data.grid import GridDiscretizer
from torchrl_mural.data.trajectory_pairs import sample_trajectory_pairs

__all__ = ["GridDiscretizer", "gather_features", "sample_trajectory_pairs", "capped_cell_indices"]
