"""Data utilities: state discretization (and the meta-batch sampler of meta-NML)."""
from __future__ import annotations

from torchrl_mural.data.grid import GridDiscretizer
from torchrl_mural.data.meta_batch import MetaBatchSampler

__all__ = ["GridDiscretizer", "MetaBatchSampler"]
