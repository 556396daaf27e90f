"""Success classifiers: exact tabular CNML, naive CNML, meta-NML and the MLE (VICE) classifier."""
from __future__ import annotations

from torchrl_mural.nml.base import SuccessClassifier
from torchrl_mural.nml.kernels import kernel_weights, query_importance_weight

__all__ = ["SuccessClassifier", "kernel_weights", "query_importance_weight"]
