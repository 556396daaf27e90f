"""The distance kernel of meta-NML (appendix eq. 13) and the importance weight of the query point (A.2.1)."""

from __future__ import annotations

import math

import torch

from torchrl_mural.nml.base import check_positive

__all__ = ["KERNEL_SCALE", "draw_by_kernel", "kernel_weights", "pairwise_kernel_weights", "query_importance_weight"]

# The paper's constant (ln 10 rounded): K = exp(-2.3) ~= 0.1 at distance lambda_dist.
KERNEL_SCALE = 2.3


def kernel_weights(x: torch.Tensor, x_query: torch.Tensor, lambda_dist: float) -> torch.Tensor:
    """K(x, x_q) = exp(-2.3 * ||x - x_q||_2 / lambda_dist), broadcast over leading dimensions.

    Args:
        x (Tensor): points, shape ``[..., d]``.
        x_query (Tensor): query points, shape broadcastable with ``x`` (e.g. ``[Q, 1, d]`` against ``[N, d]``).
        lambda_dist (float): the kernel width; the weight is 0.1 at this distance.

    Returns:
        Tensor of shape ``broadcast(x, x_query).shape[:-1]``.

    Examples:
        >>> w = kernel_weights(torch.zeros(5, 2), torch.tensor([0.5, 0.0]), lambda_dist=0.5)
        >>> w.shape
        torch.Size([5])
    """
    check_positive("lambda_dist", lambda_dist)
    dist = torch.linalg.vector_norm(x - x_query, dim=-1)
    return torch.exp(dist * (-KERNEL_SCALE / lambda_dist))


def pairwise_kernel_weights(x_query: torch.Tensor, x: torch.Tensor, lambda_dist: float) -> torch.Tensor:
    """``K(x_j, x_q)`` for every query ``[Q, d]`` and point ``[N, d]``: ``[Q, N]``, the same values as
    :func:`kernel_weights` (``torch.cdist`` without its matmul shortcut: ~3x faster than the broadcast difference
    and exact).

    Examples:
        >>> q, x = torch.randn(3, 2), torch.randn(5, 2)
        >>> torch.equal(pairwise_kernel_weights(q, x, 0.5), kernel_weights(x[None], q[:, None], 0.5))
        True
    """
    check_positive("lambda_dist", lambda_dist)
    dtype = x.dtype
    if dtype in (torch.float16, torch.bfloat16):  # cdist has no half-precision kernels: distances in float32
        x_query, x = x_query.float(), x.float()
    dist = torch.cdist(x_query, x, compute_mode="donot_use_mm_for_euclid_dist")
    return torch.exp(dist * (-KERNEL_SCALE / lambda_dist)).to(dtype)


def draw_by_kernel(weights: torch.Tensor, num: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``num`` points per row drawn with replacement ``∝ weights`` (``[T, N]`` kernel weights), and the weight
    ``Σ_i K_i / num`` each drawn point carries: the weighted draw is an unbiased estimate of ``Σ_i K_i f(x_i)`` with
    the exact normaliser. Returns ``idx [T, num]`` and ``weight [T, 1]``.

    Examples:
        >>> idx, w = draw_by_kernel(torch.tensor([[1.0, 0.0, 3.0]]), 4)
        >>> idx.shape, bool((idx != 1).all()), w.tolist()
        (torch.Size([1, 4]), True, [[1.0]])
    """
    total = weights.sum(-1, keepdim=True)
    # Far from all data every weight underflows to 0: any draw is fine then, its weight is 0.
    idx = torch.multinomial(torch.where(total > 0, weights, torch.ones_like(weights)), num, replacement=True)
    return idx, total / num


def query_importance_weight(pool_size: int, points_per_batch: int, k_query: float = 1.0) -> float:
    """Weight of the query point in each minibatch so that one pass equals the augmented objective.

    Minibatches of ``points_per_batch`` pool points cover a pool of ``pool_size`` points in
    ``ceil(pool_size / points_per_batch)`` minibatches per pass. Putting the query (with multiplier ``k_query``) into
    every minibatch at weight ``k_query / ceil(pool_size / points_per_batch)`` makes the summed per-minibatch losses of
    one pass equal ``sum_i loss_i + k_query * loss_query``: the loss on the dataset augmented with the query.

    The appendix prints the factor as ceil((b-1)/N), which is garbled. The authors' code uses this rule with
    ``points_per_batch = b`` (64, giving 1/32) in the inner loss and ``points_per_batch = B - 1`` (2047, giving 1/2)
    in the outer loss; both follow from this one function.

    Examples:
        >>> query_importance_weight(2048, 64)
        0.03125
        >>> query_importance_weight(2048, 2047)
        0.5
    """
    if int(pool_size) != pool_size or pool_size < 1:
        raise ValueError(f"pool_size must be a positive integer, got {pool_size!r}.")
    if int(points_per_batch) != points_per_batch or points_per_batch < 1:
        raise ValueError(f"points_per_batch must be a positive integer, got {points_per_batch!r}.")
    check_positive("k_query", k_query)
    return k_query / math.ceil(pool_size / points_per_batch)
