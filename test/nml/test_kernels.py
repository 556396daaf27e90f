"""The meta-NML kernel (eq. 13) and the query importance weight (A.2.1), including the one-pass identity."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from torchrl_mural.nml import kernel_weights, query_importance_weight
from torchrl_mural.nml.kernels import pairwise_kernel_weights


@pytest.mark.parametrize("lambda_dist", [0.25, 0.5, 0.6, 1.0, 3.0])
def test_kernel_is_one_tenth_at_lambda(lambda_dist):
    x_q = torch.tensor([0.3, -0.2, 1.0])
    direction = F.normalize(torch.randn(4, 3), dim=-1)
    x = x_q + lambda_dist * direction
    w = kernel_weights(x, x_q, lambda_dist)
    assert torch.allclose(w, torch.full((4,), 0.1), atol=1e-3)
    assert kernel_weights(x_q, x_q, lambda_dist).item() == 1.0
    # Monotone: closer points weigh more.
    assert (kernel_weights(x_q + 0.5 * lambda_dist * direction, x_q, lambda_dist) > w).all()


def test_kernel_broadcasts_queries_against_pool():
    pool = torch.randn(7, 2)
    queries = torch.randn(5, 2)
    w = kernel_weights(pool, queries[:, None, :], lambda_dist=0.5)
    assert w.shape == (5, 7)
    for q in range(5):
        expected = torch.exp(-2.3 * torch.linalg.vector_norm(pool - queries[q], dim=-1) / 0.5)
        assert torch.allclose(w[q], expected)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_kernel_rejects_non_positive_width(bad):
    with pytest.raises(ValueError, match="lambda_dist"):
        kernel_weights(torch.zeros(2, 2), torch.zeros(2), bad)


def test_importance_weight_values_of_the_authors_code():
    assert query_importance_weight(2048, 64) == 1 / 32  # inner loss
    assert query_importance_weight(2048, 2047) == 1 / 2  # outer loss
    assert query_importance_weight(2048, 64, k_query=2.0) == 2 / 32
    assert query_importance_weight(2048, 63) == 1 / 33  # 63 pool points per batch need 33 batches


@pytest.mark.parametrize(
    "kwargs, name", [((0, 64), "pool_size"), ((10, 0), "points_per_batch"), ((10, 2.5), "points_per_batch")]
)
def test_importance_weight_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        query_importance_weight(*kwargs)
    with pytest.raises(ValueError, match="k_query"):
        query_importance_weight(10, 3, k_query=0.0)


@pytest.mark.parametrize(
    "pool_size, points_per_batch, k_query", [(2048, 64, 1.0), (2048, 63, 1.0), (203, 16, 2.0), (50, 50, 1.0)]
)
def test_one_pass_of_weighted_minibatches_equals_augmented_loss(pool_size, points_per_batch, k_query):
    torch.manual_seed(0)
    # Real per-point losses: cross-entropy of a random linear classifier on random data.
    w_lin = torch.randn(3, 2, dtype=torch.float64)
    x = torch.randn(pool_size, 3, dtype=torch.float64)
    y = torch.randint(0, 2, (pool_size,))
    x_q, y_q = torch.randn(1, 3, dtype=torch.float64), torch.tensor([1])
    losses = F.cross_entropy(x @ w_lin, y, reduction="none")
    loss_q = F.cross_entropy(x_q @ w_lin, y_q, reduction="sum")
    augmented = losses.sum() + k_query * loss_q

    w_q = query_importance_weight(pool_size, points_per_batch, k_query)
    batches = torch.randperm(pool_size).split(points_per_batch)  # one pass, each point exactly once
    assert len(batches) == math.ceil(pool_size / points_per_batch)
    one_pass = sum(losses[b].sum() + w_q * loss_q for b in batches)
    assert torch.allclose(one_pass, augmented, rtol=1e-12, atol=0)
    # And the appendix's printed factor ceil((b-1)/N) would not give the identity (it is 1 for b <= N + 1).
    garbled = 1 / math.ceil((points_per_batch - 1) / pool_size) if points_per_batch > 1 else None
    if garbled is not None and len(batches) > 1:
        wrong = sum(losses[b].sum() + k_query * garbled * loss_q for b in batches)
        assert not torch.allclose(wrong, augmented)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_pairwise_kernel_in_half_precision(dtype):
    q, x = torch.randn(3, 2), torch.randn(5, 2)
    w = pairwise_kernel_weights(q.to(dtype), x.to(dtype), 0.5)
    assert w.dtype == dtype and w.shape == (3, 5)
    exact = pairwise_kernel_weights(q.to(dtype).float(), x.to(dtype).float(), 0.5)
    torch.testing.assert_close(w.float(), exact.to(dtype).float())
