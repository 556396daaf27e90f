"""Dynamical distance learning (Hartikainen et al., 2019): a network d(s1, s2) regressed on time-step gaps."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule

from torchrl_mural.nml.base import check_features
from torchrl_mural.nml.mle import make_mlp

__all__ = ["DynamicalDistance", "DynamicalDistanceLoss"]


class DynamicalDistance(nn.Module):
    """``d(s1, s2)``: an MLP on the concatenation ``[s1, s2]`` with one output, the expected number of steps.

    The authors' distance function (notes §3.4): (256, 256) ReLU, one linear output, not symmetric.

    Args:
        in_features (int): state dimension ``d``.
        hidden_sizes (sequence of int): hidden widths. Defaults to ``(256, 256)``.

    Examples:
        >>> d = DynamicalDistance(2, hidden_sizes=(16,))
        >>> d(torch.zeros(5, 2), torch.ones(5, 2)).shape
        torch.Size([5])
        >>> d(torch.zeros(5, 2), torch.ones(2)).shape  # one goal broadcast against a batch
        torch.Size([5])
    """

    def __init__(self, in_features: int, hidden_sizes: Sequence[int] = (256, 256)) -> None:
        super().__init__()
        if isinstance(in_features, bool) or not isinstance(in_features, int) or in_features < 1:
            raise ValueError(f"in_features must be a positive int, got {in_features!r}.")
        if len(hidden_sizes) == 0:
            raise ValueError("hidden_sizes must name at least one layer, got an empty sequence.")
        self.in_features = in_features
        self.net = make_mlp(2 * in_features, hidden_sizes, 1)

    def forward(self, s1: torch.Tensor, s2: torch.Tensor) -> torch.Tensor:
        s1 = check_features(s1, self.in_features, "s1")
        s2 = check_features(s2, self.in_features, "s2")
        s1, s2 = torch.broadcast_tensors(s1, s2)
        return self.net(torch.cat([s1, s2], dim=-1).to(self.net[0].weight.dtype)).squeeze(-1)


class DynamicalDistanceLoss(LossModule):
    """``0.5 * MSE(d(s1, s2), steps)`` on pairs of states from the same trajectory (the DDL regression).

    Reads ``observation`` (s1), ``other_observation`` (s2, later in the same trajectory) and ``distance`` (the
    number of steps between them) from the tensordict; see :func:`~torchrl_mural.data.sample_trajectory_pairs`.
    Keys are configurable with :meth:`set_keys`.

    Args:
        distance (DynamicalDistance): the distance network.

    Examples:
        >>> from tensordict import TensorDict
        >>> loss = DynamicalDistanceLoss(DynamicalDistance(2, hidden_sizes=(8,)))
        >>> td = TensorDict({"observation": torch.zeros(4, 2), "other_observation": torch.ones(4, 2),
        ...                  "distance": torch.full((4,), 3.0)}, batch_size=[4])
        >>> out = loss(td)
        >>> out["loss_distance"].backward()
    """

    @dataclass
    class _AcceptedKeys:
        observation: NestedKey = "observation"
        other_observation: NestedKey = "other_observation"
        distance: NestedKey = "distance"

    default_keys = _AcceptedKeys

    def __init__(self, distance: DynamicalDistance) -> None:
        super().__init__()
        self.distance = distance

    def _forward_value_estimator_keys(self, **kwargs) -> None:  # no value estimator in this loss
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        pred = self.distance(tensordict.get(keys.observation), tensordict.get(keys.other_observation))
        target = tensordict.get(keys.distance).to(pred.dtype).reshape(pred.shape)
        loss = 0.5 * (pred - target).pow(2).mean()
        return TensorDict({"loss_distance": loss, "distance_error": (pred - target).abs().mean().detach()}, [])
