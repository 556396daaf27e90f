"""TorchRL losses of the package."""

from __future__ import annotations

from torchrl_mural.objectives.ddl import DynamicalDistance, DynamicalDistanceLoss
from torchrl_mural.objectives.lean_sac import LeanSACLoss, LeanSoftUpdate, StackedQ
from torchrl_mural.objectives.meta_nml import MetaNMLLoss

__all__ = ["DynamicalDistance", "DynamicalDistanceLoss", "LeanSACLoss", "LeanSoftUpdate", "MetaNMLLoss", "StackedQ"]
