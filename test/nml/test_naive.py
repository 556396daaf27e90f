"""NaiveCNML: Theorem 1 by brute force, batched equals looped, uncertainty far from the data, validation."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from torchrl_mural.nml import MLEClassifier, NaiveCNML, TabularCNML, TabularLogisticModel

# Per-state counts: unseen, negatives only, balanced, mixed, positives only, one negative.
POSITIVE_COUNTS = torch.tensor([0, 0, 1, 2, 3, 0])
NEGATIVE_COUNTS = torch.tensor([0, 3, 1, 5, 0, 1])


def _tabular_data():
    states = torch.arange(len(POSITIVE_COUNTS))
    return states.repeat_interleave(POSITIVE_COUNTS), states.repeat_interleave(NEGATIVE_COUNTS)


@pytest.mark.parametrize("optimizer, lr, steps", [("adam", 0.3, 1500), ("gd", 5.0, 2000)])
def test_tabular_logistic_model_converges_to_theorem_1(optimizer, lr, steps):
    pos, neg = _tabular_data()
    num_states = len(POSITIVE_COUNTS)
    eye = torch.eye(num_states)
    naive = NaiveCNML(
        TabularLogisticModel(num_states), num_states, steps_per_query=steps, lr=lr, optimizer=optimizer, tol=1e-7
    ).fit(eye[pos], eye[neg])
    exact = TabularCNML(num_states).fit(pos, neg).p_success(torch.arange(num_states))
    p = naive.p_success(eye)
    assert (p - exact).abs().max() < 1e-3
    # The initialisation is left untouched: querying trains copies.
    assert torch.equal(naive.model.logits.detach(), torch.zeros(num_states))


def test_too_few_steps_do_not_reach_theorem_1():
    # The theorem test above can fail: with 5 steps the brute force is far from converged.
    pos, neg = _tabular_data()
    eye = torch.eye(6)
    naive = NaiveCNML(TabularLogisticModel(6), 6, steps_per_query=5, lr=0.01).fit(eye[pos], eye[neg])
    exact = TabularCNML(6).fit(pos, neg).p_success(torch.arange(6))
    assert (naive.p_success(eye) - exact).abs().max() > 1e-2


def _toy_mlp(two_logits: bool) -> nn.Module:
    torch.manual_seed(3)
    return nn.Sequential(nn.Linear(2, 16), nn.ReLU(), nn.Linear(16, 2 if two_logits else 1))


@pytest.mark.parametrize("two_logits", [True, False])
def test_batched_equals_per_query_loop(two_logits):
    torch.manual_seed(1)
    pos, neg = torch.randn(6, 2) + 1.0, torch.randn(9, 2) - 1.0
    naive = NaiveCNML(_toy_mlp(two_logits), 2, steps_per_query=60, lr=1e-2, tol=1e-4).fit(pos, neg)
    queries = torch.randn(2, 3, 2)
    batched = naive.p_success(queries)
    assert batched.shape == (2, 3)
    looped = torch.stack([naive.p_success(q) for q in queries.reshape(6, 2)]).reshape(2, 3)
    assert torch.allclose(batched, looped, atol=1e-5)
    assert ((batched > 0) & (batched < 1)).all()


def test_far_query_is_uncertain_while_mle_is_confident():
    torch.manual_seed(0)
    neg = torch.randn(20, 2) * 0.1
    pos = torch.randn(20, 2) * 0.1 + torch.tensor([1.0, 0.0])
    mle = MLEClassifier(2, hidden_sizes=(32, 32), lr=1e-2, weight_decay=0.0, batch_size=32)
    mle.fit(pos, neg, num_steps=300)
    far = torch.tensor([[6.0, 0.0], [-5.0, 3.0]])
    p_mle = mle.p_success(far).detach()
    assert ((p_mle > 0.99) | (p_mle < 0.01)).all()
    # Naive CNML from the MLE solution: far away either label can be fitted at no cost to the data.
    naive = NaiveCNML(mle.net, 2, steps_per_query=300, lr=1e-2).fit(pos, neg)
    p_cnml = naive.p_success(far)
    assert torch.allclose(p_cnml, torch.full((2,), 0.5), atol=0.05)


def test_query_weight_enters_the_objective():
    pos, neg = _tabular_data()
    eye = torch.eye(6)
    kwargs = dict(steps_per_query=1500, lr=0.3, tol=1e-7)
    p1 = NaiveCNML(TabularLogisticModel(6), 6, **kwargs).fit(eye[pos], eye[neg]).p_success(eye[[1]])
    p2 = NaiveCNML(TabularLogisticModel(6), 6, k_query=2.0, **kwargs).fit(eye[pos], eye[neg]).p_success(eye[[1]])
    # State 1 has n = 3 negatives: a query of weight k gives p = k / (n + 2k), i.e. 1/5 and 2/7.
    assert p1.item() == pytest.approx(1 / 5, abs=1e-3)
    assert p2.item() == pytest.approx(2 / 7, abs=1e-3)


def test_validation():
    model = _toy_mlp(True)
    pos, neg = torch.randn(3, 2), torch.randn(3, 2)
    for kwargs, name in [
        (dict(lr=0.0), "lr"),
        (dict(lr=-1.0), "lr"),
        (dict(steps_per_query=0), "steps_per_query"),
        (dict(optimizer="sgd"), "optimizer"),
        (dict(tol=-1.0), "tol"),
        (dict(k_query=0.0), "k_query"),
    ]:
        with pytest.raises(ValueError, match=name):
            NaiveCNML(model, 2, **kwargs)
    naive = NaiveCNML(model, 2, steps_per_query=2)
    with pytest.raises(ValueError, match="positives"):
        naive.fit(torch.randn(3, 3), neg)
    with pytest.raises(ValueError, match="negatives is empty"):
        naive.fit(pos, torch.zeros(0, 2))
    with pytest.raises(ValueError, match="non-finite"):
        naive.fit(pos, torch.tensor([[0.0, float("inf")]]))
    with pytest.raises(ValueError, match="logits"):
        NaiveCNML(nn.Linear(2, 3), 2).fit(pos, neg)
    naive.fit(pos, neg)
    with pytest.raises(ValueError, match="x"):
        naive.p_success(torch.zeros(4, 5))


def test_before_any_fit_each_label_trains_on_the_query_alone():
    # D is empty: CNML of a model that has seen nothing. From zero logits, training on (x, 1) and on (x, 0) moves the
    # logit symmetrically, so p = 1/2 exactly (the training script labels its first states before the first fit).
    naive = NaiveCNML(TabularLogisticModel(3), 3, steps_per_query=20, lr=0.5, optimizer="gd")
    p = naive.p_success(torch.eye(3))
    torch.testing.assert_close(p, torch.full((3,), 0.5))
    assert naive.last_query_steps == 20  # it really trained (a query alone never reaches a zero gradient)
