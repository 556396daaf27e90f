"""Network parts for actors, critics and classifiers: input encodings that lift the spectral bias of MLPs."""

from __future__ import annotations

from torchrl_mural.modules.fourier import EncodedMLP, FourierFeatures

__all__ = ["EncodedMLP", "FourierFeatures"]
