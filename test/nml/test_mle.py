"""MLEClassifier (VICE): learns, mixup keeps float soft labels, weight decay reaches the loss, validation."""

from __future__ import annotations

import pytest
import torch

from torchrl_mural.nml import MLEClassifier
from torchrl_mural.nml.mle import mixup


def test_learns_a_separable_toy_set():
    torch.manual_seed(0)
    pos = torch.randn(64, 2) * 0.2 + torch.tensor([1.0, 1.0])
    neg = torch.randn(64, 2) * 0.2 - torch.tensor([1.0, 1.0])
    clf = MLEClassifier(2, hidden_sizes=(32, 32), lr=1e-2, batch_size=32)
    before = clf.p_success(torch.tensor([[1.0, 1.0]])).item()
    clf.fit(pos, neg, num_steps=200)
    p = clf.p_success(torch.cat([pos, neg])).detach()
    assert (p[:64] > 0.9).all() and (p[64:] < 0.1).all()
    assert clf.p_success(torch.tensor([[1.0, 1.0]])).item() > before
    assert clf.logit(torch.zeros(3, 4, 2)).shape == (3, 4)
    assert torch.allclose(clf(pos[:5]), torch.sigmoid(clf.logit(pos[:5])))


def test_mixup_returns_float_soft_labels():
    torch.manual_seed(0)
    x = torch.cat([torch.ones(32, 1), torch.zeros(32, 1)])
    y = torch.cat([torch.ones(32, dtype=torch.long), torch.zeros(32, dtype=torch.long)])  # integer labels in
    x_mixed, y_mixed = mixup(x, y, alpha=1.0)
    assert y_mixed.is_floating_point()
    # On this data the mixed label equals the mixed feature; truncation to int would break that.
    assert torch.allclose(y_mixed, x_mixed[:, 0])
    assert ((y_mixed > 0.01) & (y_mixed < 0.99)).sum() > 10


def test_mixup_training_learns_interpolated_probabilities():
    # Positives at 1, negatives at 0: soft-label mixup teaches p(x) ~ x in between. With labels truncated to
    # integers (the authors' int32 placeholder) every mixed point would be a negative and p(0.75) would be ~0.
    torch.manual_seed(0)
    clf = MLEClassifier(1, hidden_sizes=(32, 32), lr=1e-2, weight_decay=0.0, mixup_alpha=1.0, batch_size=64)
    clf.fit(torch.ones(8, 1), torch.zeros(8, 1), num_steps=400)
    p = clf.p_success(torch.tensor([[0.25], [0.5], [0.75]])).detach()
    assert p[0] < 0.4 and 0.3 < p[1] < 0.7 and p[2] > 0.6


def _fit_weights(weight_decay):
    torch.manual_seed(0)
    clf = MLEClassifier(2, hidden_sizes=(16,), lr=1e-2, weight_decay=weight_decay, batch_size=16)
    pos, neg = torch.randn(16, 2) + 2.0, torch.randn(16, 2) - 2.0
    clf.fit(pos, neg, num_steps=200)
    return torch.cat([p.detach().flatten() for p in clf.net.parameters()]), clf


def test_weight_decay_changes_the_solution():
    plain, clf0 = _fit_weights(0.0)
    decayed, clf1 = _fit_weights(5e-2)
    assert not torch.allclose(plain, decayed, atol=1e-3)

    def weight_norm(c):
        return sum(m.weight.pow(2).sum() for m in c.net if isinstance(m, torch.nn.Linear))

    assert weight_norm(clf1) < weight_norm(clf0)
    assert clf0.regularization().item() == 0.0
    assert clf1.regularization().item() == pytest.approx(5e-2 * weight_norm(clf1).item(), rel=1e-5)


def test_fit_warm_starts():
    torch.manual_seed(0)
    pos, neg = torch.randn(16, 2) + 2.0, torch.randn(16, 2) - 2.0
    clf = MLEClassifier(2, hidden_sizes=(16,), lr=1e-2, batch_size=16)
    clf.fit(pos, neg, num_steps=3)
    first = clf.net[0].weight.detach().clone()
    clf.fit(pos, neg, num_steps=3)
    assert clf.optimizer.state[clf.net[0].weight]["step"].item() == 6
    assert not torch.equal(first, clf.net[0].weight)


def test_validation():
    for kwargs, name in [
        (dict(lr=0.0), "lr"),
        (dict(lr=-1e-3), "lr"),
        (dict(weight_decay=-1.0), "weight_decay"),
        (dict(mixup_alpha=-0.5), "mixup_alpha"),
        (dict(batch_size=0), "batch_size"),
        (dict(hidden_sizes=(0,)), "hidden_sizes"),
    ]:
        with pytest.raises(ValueError, match=name):
            MLEClassifier(2, **kwargs)
    with pytest.raises(ValueError, match="in_features"):
        MLEClassifier(0)
    clf = MLEClassifier(2, hidden_sizes=(8,))
    pos, neg = torch.randn(4, 2), torch.randn(4, 2)
    with pytest.raises(ValueError, match="num_steps"):
        clf.fit(pos, neg, num_steps=0)
    with pytest.raises(ValueError, match="positives is empty"):
        clf.fit(torch.zeros(0, 2), neg, num_steps=1)
    with pytest.raises(ValueError, match="negatives"):
        clf.fit(pos, torch.randn(4, 3), num_steps=1)
    with pytest.raises(ValueError, match="non-finite"):
        clf.fit(pos, torch.tensor([[float("nan"), 0.0]]), num_steps=1)
    with pytest.raises(ValueError, match="x"):
        clf.p_success(torch.zeros(3))
    with pytest.raises(ValueError, match="mixup_alpha"):
        mixup(pos, torch.ones(4), alpha=0.0)
