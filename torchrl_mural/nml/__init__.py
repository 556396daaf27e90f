"""Success classifiers: exact tabular CNML, naive CNML, meta-NML and the MLE (VICE) classifier."""

from __future__ import annotations

from torchrl_mural.nml.base import SuccessClassifier
from torchrl_mural.nml.kernels import kernel_weights, query_importance_weight
from torchrl_mural.nml.meta_nml import MetaNML
from torchrl_mural.nml.mle import MLEClassifier
from torchrl_mural.nml.naive import NaiveCNML, TabularLogisticModel
from torchrl_mural.nml.tabular import TabularCNML

__all__ = [
    "MLEClassifier",
    "MetaNML",
    "NaiveCNML",
    "SuccessClassifier",
    "TabularCNML",
    "TabularLogisticModel",
    "kernel_weights",
    "query_importance_weight",
]
