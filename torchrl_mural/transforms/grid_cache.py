"""A learned reward cached on a grid over a low-dimensional state box: labelling cost flat in the replay size."""

from __future__ import annotations

import itertools

import torch

from torchrl_mural.transforms.state_reward import StateRewardTransform

__all__ = ["GridRewardCache", "multilinear_interpolate"]


def multilinear_interpolate(
    table: torch.Tensor, low: torch.Tensor, high: torch.Tensor, x: torch.Tensor
) -> torch.Tensor:
    """Values at ``x`` ``[..., d]`` of the function sampled at the nodes ``table`` ``[b+1, ..., b+1]`` (``d`` dims)
    of a regular grid over the box ``[low, high]``; points outside the box take the value of its nearest point.

    Exact on affine functions (and on any function multilinear within each cell).

    Examples:
        >>> low, high = torch.zeros(2), torch.ones(2)
        >>> axis = torch.linspace(0, 1, 5)
        >>> table = 2 * axis[:, None] - 3 * axis[None, :] + 1          # f(x, y) = 2x - 3y + 1 on the nodes
        >>> multilinear_interpolate(table, low, high, torch.tensor([[0.3, 0.55], [2.0, 0.0]]))
        tensor([-0.0500,  3.0000])
    """
    d = x.shape[-1]
    if table.ndim != d or len(set(table.shape)) != 1 or table.shape[0] < 2:
        raise ValueError(f"table must be a [b+1]^{d} grid with b >= 1, got shape {tuple(table.shape)}.")
    bins = table.shape[0] - 1
    flat_x = x.reshape(-1, d).to(table.dtype)
    u = ((flat_x - low) / (high - low) * bins).clamp(0, bins)
    cell = u.floor().clamp(max=bins - 1)
    frac = u - cell
    cell = cell.long()
    strides = torch.tensor([(bins + 1) ** (d - 1 - i) for i in range(d)], device=x.device)
    flat_table = table.reshape(-1)
    out = torch.zeros(len(flat_x), dtype=table.dtype, device=x.device)
    for corner in itertools.product((0, 1), repeat=d):
        offset = torch.tensor(corner, device=x.device)
        weight = torch.where(offset.bool(), frac, 1 - frac).prod(-1)
        out = out + weight * flat_table[((cell + offset) * strides).sum(-1)]
    return out.reshape(x.shape[:-1])


class GridRewardCache(StateRewardTransform):
    """A state reward evaluated once per model update on the nodes of a grid, then read by interpolation.

    The learned reward of a low-dimensional state (the point mazes' (x, y)) changes only when its model is
    trained. Evaluating it on ``(bins + 1) ** d`` grid nodes after each update (:meth:`refresh`) and interpolating
    makes labelling cost O(grid) per update and O(1) per transition, whatever the replay size: every sampled batch
    can be relabelled with the current model for the price of a gather. The price is the interpolation error
    (measured by ``benchmarks/bench_epoch.py``; sharp features narrower than a cell are smoothed).

    The wrapped transform keeps its keys, score and overwrite/add behaviour; this transform replaces its
    :meth:`reward` only. Call :meth:`refresh` whenever the wrapped model changes (``RewardPipeline.after_update``
    does); until the first refresh, the first :meth:`reward` call builds the table.

    Args:
        transform (StateRewardTransform): the exact reward (e.g. a ``MetaNMLRewardTransform``).
        low, high (Tensor): ``[d]`` bounds of the scored state.

    Keyword Args:
        bins (int): cells per dimension. Defaults to ``64``.
        chunk (int): nodes per call of the wrapped reward. Defaults to ``8192``.

    Examples:
        >>> class Linear(StateRewardTransform):
        ...     def reward(self, x):
        ...         return (x[..., :1] - 2 * x[..., 1:]).to(torch.float32)
        >>> cache = GridRewardCache(Linear(score="state"), -torch.ones(2), torch.ones(2), bins=8)
        >>> x = torch.rand(5, 2) * 2 - 1
        >>> torch.allclose(cache.reward(x), Linear(score="state").reward(x), atol=1e-5)
        True
    """

    def __init__(
        self,
        transform: StateRewardTransform,
        low: torch.Tensor,
        high: torch.Tensor,
        *,
        bins: int = 64,
        chunk: int = 8192,
    ) -> None:
        if not isinstance(transform, StateRewardTransform):
            raise TypeError(f"transform must be a StateRewardTransform, got {type(transform).__name__}.")
        low, high = torch.as_tensor(low, dtype=torch.float32), torch.as_tensor(high, dtype=torch.float32)
        if low.ndim != 1 or low.shape != high.shape or not bool((high > low).all()):
            raise ValueError(
                f"low and high must be [d] bounds with high > low, got {low.tolist()} and {high.tolist()}."
            )
        if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
            raise ValueError(f"bins must be an int >= 1, got {bins!r}.")
        if (bins + 1) ** len(low) > 2_000_000:
            raise ValueError(
                f"a grid of {bins + 1}^{len(low)} nodes is too large: the cache is for low-dimensional states "
                "(use placement refresh or replay_buffer without a cache)."
            )
        super().__init__(in_keys=transform.in_keys, out_keys=transform.out_keys, score=transform.score)
        self.transform = transform
        self.additive = transform.additive
        self.bins, self.chunk = bins, int(chunk)
        self.register_buffer("low", low)
        self.register_buffer("high", high)
        # Not persistent: a loaded model rebuilds it on the first reward (a checkpoint need not store it).
        self.register_buffer("table", torch.empty(0), persistent=False)
        self.refreshes = 0

    def nodes(self) -> torch.Tensor:
        """The grid's nodes ``[(bins + 1) ** d, d]``, last dimension fastest."""
        axes = [torch.linspace(float(lo), float(hi), self.bins + 1) for lo, hi in zip(self.low, self.high)]
        return torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(axes))

    def refresh(self) -> None:
        """Evaluate the wrapped reward on every node (the model just changed)."""
        nodes = self.nodes().to(self.low.device)
        values = torch.cat([self.transform.reward(c)[..., 0] for c in nodes.split(self.chunk)])
        self.table = values.reshape((self.bins + 1,) * len(self.low)).to(torch.float32)
        self.refreshes += 1

    def reward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != len(self.low):
            raise ValueError(f"GridRewardCache: states must have shape [..., {len(self.low)}], got {tuple(x.shape)}.")
        if self.table.numel() == 0:
            self.refresh()
        return multilinear_interpolate(self.table, self.low, self.high, x).unsqueeze(-1)
