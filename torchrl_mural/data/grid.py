"""A uniform grid over a box of continuous states: maps states to integer cell ids (row-major)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from torchrl_mural.nml.base import check_features

__all__ = ["GridDiscretizer"]


def _as_vector(name: str, value: float | Sequence[float] | torch.Tensor, dim: int | None) -> torch.Tensor:
    t = torch.as_tensor(value, dtype=torch.float64).flatten()
    if t.numel() == 0:
        raise ValueError(f"{name} must be a non-empty number or sequence, got {value!r}.")
    if dim is not None and t.numel() not in (1, dim):
        raise ValueError(f"{name} must have {dim} entries (or one, broadcast), got {t.numel()}.")
    if not torch.isfinite(t).all():
        raise ValueError(f"{name} must be finite, got {value!r}.")
    return t.expand(dim).clone() if dim is not None else t


class GridDiscretizer(nn.Module):
    """Uniform grid over the box ``[low, high]``: continuous states ``[..., d]`` -> integer cell ids ``[...]``.

    Each coordinate is clipped to the box and binned as ``clip(floor((s - low) / width), 0, bins - 1)`` with
    ``width = (high - low) / bins``; the per-dimension indices are flattened row-major (the last dimension varies
    fastest), so ids lie in ``[0, num_cells)``. States outside the box fall into the nearest border cell, which is
    what a count table wants for states that a wall or a numerical overshoot put just outside the box.

    The bounds are buffers, so the grid moves with ``.to(device)`` and round-trips through ``state_dict``.

    Args:
        low: lower corner, a number or a sequence of ``d`` numbers.
        high: upper corner, same form; every entry must exceed the matching ``low``.
        bins: cells per dimension, an int (same for every dimension) or a sequence of ``d`` positive ints.

    Examples:
        >>> grid = GridDiscretizer([0.0, 0.0], [1.0, 1.0], bins=4)
        >>> grid.num_cells
        16
        >>> grid(torch.tensor([[0.1, 0.1], [0.1, 0.9], [1.0, 1.0], [-5.0, 0.3]]))
        tensor([ 0,  3, 15,  1])
        >>> grid.cell_centers()[3]
        tensor([0.1250, 0.8750])
    """

    def __init__(
        self,
        low: float | Sequence[float] | torch.Tensor,
        high: float | Sequence[float] | torch.Tensor,
        bins: int | Sequence[int] | torch.Tensor,
    ) -> None:
        super().__init__()
        sizes = [torch.as_tensor(v).numel() for v in (low, high, bins)]
        dim = max(sizes)
        low_t = _as_vector("low", low, dim)
        high_t = _as_vector("high", high, dim)
        if not (high_t > low_t).all():
            raise ValueError(
                f"high must exceed low in every dimension, got low={low_t.tolist()}, high={high_t.tolist()}."
            )
        bins_t = torch.as_tensor(bins).flatten()
        if bins_t.is_floating_point() or bins_t.dtype == torch.bool or bins_t.numel() not in (1, dim):
            raise ValueError(f"bins must be an int or a sequence of {dim} ints, got {bins!r}.")
        bins_t = bins_t.to(torch.long).expand(dim).clone()
        if (bins_t < 1).any():
            raise ValueError(f"bins must be positive, got {bins_t.tolist()}.")
        # Row-major strides: the last dimension varies fastest.
        strides = torch.ones(dim, dtype=torch.long)
        for k in range(dim - 2, -1, -1):
            strides[k] = strides[k + 1] * bins_t[k + 1]
        self.in_features = dim
        self.num_cells = int(math.prod(bins_t.tolist()))
        # Bounds in float64 so that cell boundaries do not shift with the states' dtype.
        self.register_buffer("low", low_t)
        self.register_buffer("high", high_t)
        self.register_buffer("bins", bins_t)
        self.register_buffer("strides", strides)

    @property
    def width(self) -> torch.Tensor:
        """Cell width per dimension, shape ``[d]``."""
        return (self.high - self.low) / self.bins

    def multi_index(self, states: torch.Tensor) -> torch.Tensor:
        """Per-dimension cell indices of ``states`` ``[..., d]``, as a long tensor of the same shape."""
        states = check_features(states, self.in_features, "states")
        idx = torch.floor((states.to(torch.float64) - self.low) / self.width).to(torch.long)
        return torch.minimum(idx.clamp_min(0), self.bins - 1)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        """Cell ids of ``states`` ``[..., d]``: a long tensor of shape ``[...]`` with values in ``[0, num_cells)``."""
        return (self.multi_index(states) * self.strides).sum(-1)

    def cell_centers(self) -> torch.Tensor:
        """Centres of all cells in id order, shape ``[num_cells, d]`` (float32); ``self(cell_centers())`` is
        ``arange``."""
        ids = torch.arange(self.num_cells, device=self.low.device)
        idx = (ids[:, None] // self.strides) % self.bins
        return (self.low + (idx.to(torch.float64) + 0.5) * self.width).to(torch.get_default_dtype())

    def extra_repr(self) -> str:
        return f"low={self.low.tolist()}, high={self.high.tolist()}, bins={self.bins.tolist()}"
