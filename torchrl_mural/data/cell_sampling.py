"""Drawing visited states with each region's visit count capped, so that no region dominates the negatives.

Why (issue 19, "make success stay"): CNML's negatives are the replay's states drawn uniformly, so a region's share
of the negative pool is its share of the agent's time. Once the agent sits at the goal (≈ 55 % of the training steps
in our maze runs), the goal's own visits outnumber the success examples in the pool and its reward falls below that
of any unvisited state (tabular CNML: (G+1)/(N+G+2) < ½ once N > G): the reward pushes the agent away from what it
was asked to reach. Here the states are binned into cells of side ``cell_size``; a cell is drawn in proportion to
``min(visits, cap)``, the cap being the ``cap_quantile`` quantile of the occupied cells' visit counts, then a state
uniformly within it. Rarely visited cells (under the cap) keep CNML's count-proportional weight, hence its inverse-
count bonus at the frontier; heavily visited ones (the start, the goal once found) stop gaining negatives at the cap.
``cap_quantile = 1`` is the uniform draw over the stored states (the paper), ``0`` the uniform draw over occupied
cells.
"""

from __future__ import annotations

import torch

__all__ = ["capped_cell_indices"]

_MAX_CELL_KEYS = 2.0**62  # grids with more cells than this fall back to a row-wise unique (no int64 overflow)


def capped_cell_indices(
    points: torch.Tensor,
    num_samples: int,
    cell_size: float,
    cap_quantile: float = 0.5,
    *,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Indices of ``num_samples`` rows of ``points``: a cell drawn in proportion to its capped count, then a row in it.

    The cells are the axis-aligned grid of side ``cell_size`` over the rows' coordinates (every dimension). Drawn
    with replacement, like the uniform draw it replaces.

    Args:
        points (Tensor): ``[n, d]`` states (the classifier's input space), n ≥ 1.
        num_samples (int): how many indices, ≥ 1.
        cell_size (float): side of a cell, > 0, in the units of ``points``.
        cap_quantile (float): the cap on a cell's count, as a quantile in [0, 1] of the occupied cells' counts:
            0 draws every occupied cell equally often, 1 every row equally often. Defaults to ``0.5`` (the median).

    Keyword Args:
        generator (torch.Generator, optional): the random stream; the global one when ``None``.

    Returns:
        a ``[num_samples]`` long tensor of row indices into ``points``.

    Examples:
        >>> points = torch.cat([torch.zeros(998, 2), torch.full((1, 2), 5.0), torch.full((1, 2), 9.0)])
        >>> g = torch.Generator().manual_seed(0)
        >>> index = capped_cell_indices(points, 30_000, 0.5, cap_quantile=0.0, generator=g)  # 3 cells, equal
        >>> round(float((index == 998).float().mean()), 2)
        0.33
        >>> index = capped_cell_indices(points, 30_000, 0.5, cap_quantile=1.0, generator=g)  # every row equal
        >>> round(float((index == 998).float().mean()), 3)
        0.001
    """
    if not isinstance(points, torch.Tensor) or points.ndim != 2 or len(points) == 0:
        shape = tuple(points.shape) if isinstance(points, torch.Tensor) else type(points).__name__
        raise ValueError(f"capped_cell_indices: points must be a non-empty [n, d] tensor, got {shape}.")
    if not float(cell_size) > 0:
        raise ValueError(f"capped_cell_indices: cell_size must be > 0, got {cell_size}.")
    if not 0.0 <= float(cap_quantile) <= 1.0:
        raise ValueError(f"capped_cell_indices: cap_quantile must be in [0, 1], got {cap_quantile}.")
    if int(num_samples) < 1:
        raise ValueError(f"capped_cell_indices: num_samples must be >= 1, got {num_samples}.")
    cells = torch.floor(points.double() / float(cell_size)).to(torch.int64)
    cells = cells - cells.min(0).values
    spans = cells.max(0).values + 1
    if float(torch.prod(spans.double())) < _MAX_CELL_KEYS:
        # One int64 key per cell, dim 0 most significant: keys sort as the rows sort, so the cells (and the draw)
        # are those of the row-wise unique below, which is several times slower.
        strides = torch.flip(torch.cumprod(torch.cat([spans.new_ones(1), torch.flip(spans, (0,))[:-1]]), 0), (0,))
        cells = (cells * strides).sum(-1)
    _, cell_of_point, cell_counts = torch.unique(cells, dim=0, return_inverse=True, return_counts=True)
    by_cell = torch.argsort(cell_of_point, stable=True)  # the rows of cell c are by_cell[start[c]: start[c] + count[c]]
    cell_start = torch.cumsum(cell_counts, 0) - cell_counts
    counts = cell_counts.double()
    cap = torch.quantile(counts, float(cap_quantile), interpolation="lower")  # an occupied cell's count: cap >= 1
    chosen = torch.multinomial(torch.minimum(counts, cap), int(num_samples), replacement=True, generator=generator)
    offset = (torch.rand(int(num_samples), generator=generator, dtype=torch.float64) * cell_counts[chosen]).long()
    offset = torch.minimum(offset, cell_counts[chosen] - 1)  # rand < 1, but guard the float edge
    return by_cell[cell_start[chosen] + offset]
