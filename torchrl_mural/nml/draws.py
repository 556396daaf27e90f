"""Adaptation sets that are a function of the query: per-state random offsets and the draws built on them.

Meta-NML adapts each query on a random subset of its context. Drawn afresh on every call, the same state gets a
different reward each time it is scored (sampling noise SAC must average out). A *fixed* draw keeps each query's
distribution and makes the subset a deterministic function of (query, fit): the randomness is a per-fit seed and
per-context-point uniforms drawn once when the context is set, and a hash of the query's bits.
"""

from __future__ import annotations

import torch

__all__ = ["query_offsets", "systematic_draw_by_kernel", "uniform_subsets"]

_MASK = 0x7FFFFFFF  # 31-bit arithmetic in int64: products of two 31-bit values never overflow
_MULTIPLIERS = (0x2C1B3C6D, 0x297A2D39, 0x5BD1E995)


def _mix(h: torch.Tensor) -> torch.Tensor:
    h = h ^ (h >> 15)
    h = (h * _MULTIPLIERS[0]) & _MASK
    h = h ^ (h >> 13)
    h = (h * _MULTIPLIERS[1]) & _MASK
    return h ^ (h >> 16)


def query_offsets(x: torch.Tensor, seed: int) -> torch.Tensor:
    """A uniform number in [0, 1) per row of ``x`` ``[Q, d]``, a hash of the row's float32 bits and ``seed``.

    Exact integer arithmetic: the same row gives the same offset whatever batch it comes in.

    Examples:
        >>> x = torch.tensor([[0.5, 1.0], [2.0, -3.0]])
        >>> a = query_offsets(x, seed=7)
        >>> bool(torch.equal(a[1:], query_offsets(x[1:], seed=7))), bool(((a >= 0) & (a < 1)).all())
        (True, True)
    """
    bits = x.detach().to(torch.float32).contiguous().view(torch.int32).to(torch.int64) & 0xFFFFFFFF
    h = torch.full(bits.shape[:1], int(seed) & _MASK, dtype=torch.int64, device=x.device)
    for k in range(bits.shape[-1]):
        word = bits[:, k]
        h = _mix(h ^ (word & 0xFFFF) ^ ((word >> 16) * _MULTIPLIERS[2] & _MASK))
    return h.to(torch.float64) / float(_MASK + 1)


def systematic_draw_by_kernel(
    weights: torch.Tensor, num: int, offsets: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``num`` points per row ``∝ weights`` (``[T, N]``) by systematic sampling at ``(offsets + j) / num`` of each
    row's cumulative weight, and the weight ``Σ_i K_i / num`` each drawn point carries.

    Unbiased like a multinomial draw (each point is expected ``num · K_i / Σ K`` times) with less variance, and a
    deterministic function of the row and its offset. Returns ``idx [T, num]`` and ``weight [T, 1]``.

    Examples:
        >>> idx, w = systematic_draw_by_kernel(torch.tensor([[1.0, 0.0, 3.0]]), 4, torch.tensor([0.5]))
        >>> idx.tolist(), w.tolist()
        ([[0, 2, 2, 2]], [[1.0]])
    """
    total = weights.sum(-1, keepdim=True)
    # Far from all data every weight underflows to 0: any draw is fine then, its weight is 0.
    safe = torch.where(total > 0, weights, torch.ones_like(weights)).to(torch.float64)
    cdf = safe.cumsum(-1)
    steps = torch.arange(num, dtype=torch.float64, device=weights.device)
    positions = (offsets.to(torch.float64)[:, None] + steps) / num * cdf[:, -1:]
    idx = torch.searchsorted(cdf, positions, right=True).clamp_max(weights.shape[-1] - 1)
    return idx, total / num


def uniform_subsets(point_noise: torch.Tensor, offsets: torch.Tensor, num: int) -> torch.Tensor:
    """``num`` of ``N`` context points per query, without replacement: the ``num`` smallest of
    ``frac(point_noise + offset)``. With ``point_noise`` i.i.d. uniform each query's subset is a uniform random
    subset, a deterministic function of its offset. Returns ``[T, num]`` indices.

    Examples:
        >>> uniform_subsets(torch.tensor([0.1, 0.6, 0.3]), torch.tensor([0.0, 0.5]), 2).tolist()
        [[0, 2], [1, 0]]
    """
    keys = torch.frac(point_noise[None, :] + offsets.to(point_noise.dtype)[:, None])
    return keys.topk(num, dim=-1, largest=False, sorted=True).indices
