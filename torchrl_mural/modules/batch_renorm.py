"""Batch renormalisation for CrossQ critics (``optim.loss=crossq``): TorchRL's ``BatchRenorm1d`` with its warm-up
counter capped, and the critic MLP that places it as CrossQ does."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchrl.modules import BatchRenorm1d

__all__ = ["CappedBatchRenorm1d", "batch_renorm_mlp"]


class CappedBatchRenorm1d(BatchRenorm1d):
    """``torchrl.modules.BatchRenorm1d`` (its parameters, buffers and options) with the update counter capped at
    ``warmup_steps`` and a leaner forward.

    Deviations, and why:

    - In TorchRL 0.15 the counter's cap (``num_batches_tracked.clamp_max(...)``) is not done in place, so the
      counter keeps growing and the step warm-up factor ``num_batches_tracked // warmup_steps`` becomes 2, 3, ...
      after 2x, 3x ``warmup_steps`` batches: the renormalisation terms ``r - 1`` and ``d`` are then scaled past
      their clamps ``max_r`` and ``max_d``. Here the counter stops at ``warmup_steps``, so the factor stays at 1
      once warmed up: batch renormalisation as defined (Ioffe, 2017) and as CrossQ uses it.
    - The batch variance is the mean of the squared centred batch rather than ``Tensor.var``, which is ~6x slower
      on CPU for a (512, 128) batch (~4x under ``vmap``, as CrossQLoss calls its critics;
      benchmarks/bench_batch_renorm.py); the values agree to float rounding (test/objectives/test_crossq.py).

    Inputs are ``(batch, num_features)``.

    Examples:
        >>> norm = CappedBatchRenorm1d(3, warmup_steps=10)
        >>> for _ in range(25):
        ...     _ = norm(torch.randn(8, 3))
        >>> int(norm.num_batches_tracked)
        10
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 2 or x.shape[-1] != self.num_features:
            raise ValueError(
                f"{type(self).__name__} expects inputs of shape (batch, {self.num_features}), got {tuple(x.shape)}."
            )
        running_std = (self.running_var + self.eps).sqrt()
        if not self.training:
            return (x - self.running_mean) / running_std * self.weight + self.bias
        if x.shape[0] < 2:
            raise ValueError(f"{type(self).__name__} needs batches of 2 or more in training mode, got {x.shape[0]}.")
        b_mean = x.mean(0)
        centred = x - b_mean
        b_var = centred.square().mean(0)
        b_std = (b_var + self.eps).sqrt()
        with torch.no_grad():
            r = (b_std / running_std).clamp(1 / self.max_r, self.max_r)
            d = ((b_mean - self.running_mean) / running_std).clamp(-self.max_d, self.max_d)
            if self.warmup_steps > 0:  # plain batch norm (r = 1, d = 0) until warmed up, then the full terms
                factor = (
                    (self.num_batches_tracked / self.warmup_steps)
                    if self.smooth
                    else (self.num_batches_tracked // self.warmup_steps)
                )
                r = 1.0 + (r - 1.0) * factor
                d = d * factor
            # out of place, then copied: vmap (CrossQLoss's critic ensemble) batches every op here
            self.running_var.copy_(
                self.running_var + self.momentum * (b_var * (x.shape[0] / (x.shape[0] - 1)) - self.running_var)
            )
            self.running_mean.copy_(self.running_mean + self.momentum * (b_mean - self.running_mean))
            self.num_batches_tracked.copy_((self.num_batches_tracked + 1).clamp(max=max(self.warmup_steps, 1)))
        return (centred / b_std * r + d) * self.weight + self.bias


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
