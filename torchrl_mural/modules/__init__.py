"""Network parts for actors, critics and classifiers: input encodings that lift the spectral bias of MLPs, and the
batch-renormalised critic of CrossQ."""

from __future__ import annotations

from torchrl_mural.modules.batch_renorm import CappedBatchRenorm1d, batch_renorm_mlp
from torchrl_mural.modules.fourier import EncodedMLP, FourierFeatures

__all__ = ["CappedBatchRenorm1d", "EncodedMLP", "FourierFeatures", "batch_renorm_mlp"]
