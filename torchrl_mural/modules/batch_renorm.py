"""Batch renormalisation for CrossQ critics (``optim.loss=crossq``): TorchRL's ``BatchRenorm1d`` with its warm-up
counter capped, and the critic MLP that places it as CrossQ does."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchrl.modules import BatchRenorm1d

__all__ = ["CappedBatchRenorm1d", "batch_renorm_mlp"]


class CappedBatchRenorm1d(BatchRenorm1d):
    """``torchrl.modules.BatchRenorm1d`` whose update counter stops at ``warmup_steps``.

    Deviation, and why: in TorchRL 0.15 the counter's cap (``num_batches_tracked.clamp_max(...)``) is not done in
    place, so the counter keeps growing and the step warm-up factor ``num_batches_tracked // warmup_steps`` becomes
    2, 3, ... after 2x, 3x ``warmup_steps`` batches: the renormalisation terms ``r - 1`` and ``d`` are then scaled
    past their clamps ``max_r`` and ``max_d``. Capping the counter in place after each training batch keeps the
    factor at 1 once warmed up, which is batch renormalisation as defined (Ioffe, 2017) and as CrossQ uses it.

    Examples:
        >>> norm = CappedBatchRenorm1d(3, warmup_steps=10)
        >>> for _ in range(25):
        ...     _ = norm(torch.randn(8, 3))
        >>> int(norm.num_batches_tracked)
        10
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = super().forward(x)
        if self.training:
            with torch.no_grad():  # out of place, then copied: vmap (CrossQLoss's critic ensemble) batches both
                self.num_batches_tracked.copy_(self.num_batches_tracked.clamp(max=self.warmup_steps))
        return out


def batch_renorm_mlp(
    in_features: int,
    hidden_sizes: Sequence[int],
    out_features: int = 1,
    *,
    momentum: float = 0.01,
    warmup_steps: int = 100_000,
) -> nn.Sequential:
    """A CrossQ critic body: batch renormalisation of the input and after every hidden ReLU, then a linear head.

    In training mode each forward normalises with the statistics of the batch it is given, which is why CrossQ
    evaluates ``(s, a)`` and ``(s', a')`` in one joined batch (``torchrl.objectives.CrossQLoss``); in eval mode
    it uses the running statistics.

    Args:
        in_features (int): the input width (encoded observation plus action).
        hidden_sizes (sequence of int): widths of the hidden layers.
        out_features (int): the output width (1 for a Q value).
        momentum (float): the running statistics' update rate, in (0, 1].
        warmup_steps (int): training batches of plain batch normalisation before the renormalisation terms apply.

    Examples:
        >>> net = batch_renorm_mlp(4, [16, 16])
        >>> net(torch.randn(32, 4)).shape
        torch.Size([32, 1])
        >>> sum(isinstance(m, CappedBatchRenorm1d) for m in net)
        3
    """
    if isinstance(in_features, bool) or not isinstance(in_features, int) or in_features < 1:
        raise ValueError(f"in_features must be a positive int, got {in_features!r}.")
    hidden = list(hidden_sizes)
    if not hidden or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in hidden):
        raise ValueError(f"hidden_sizes must be a non-empty list of positive ints, got {hidden_sizes!r}.")
    if not 0.0 < float(momentum) <= 1.0:
        raise ValueError(f"momentum must be in (0, 1], got {momentum!r}.")
    if isinstance(warmup_steps, bool) or not isinstance(warmup_steps, int) or warmup_steps < 0:
        raise ValueError(f"warmup_steps must be an int >= 0, got {warmup_steps!r}.")

    def norm(width: int) -> CappedBatchRenorm1d:
        return CappedBatchRenorm1d(width, momentum=float(momentum), warmup_steps=warmup_steps)

    layers: list[nn.Module] = [norm(in_features)]
    width = in_features
    for size in hidden:
        layers += [nn.Linear(width, size), nn.ReLU(), norm(size)]
        width = size
    layers.append(nn.Linear(width, out_features))
    return nn.Sequential(*layers)
