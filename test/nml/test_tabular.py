"""TabularCNML: Theorem 1 exactly, incremental counting, inverse counts, validation, state_dict."""

from __future__ import annotations

from fractions import Fraction

import pytest
import torch

from torchrl_mural.data import GridDiscretizer
from torchrl_mural.nml import TabularCNML


def _dataset(num_states=10, seed=0):
    g = torch.Generator().manual_seed(seed)
    pos = torch.randint(0, num_states, (37,), generator=g)
    neg = torch.randint(0, num_states, (113,), generator=g)
    return pos, neg


def test_theorem_1_exact():
    pos, neg = _dataset()
    cnml = TabularCNML(10).fit(pos, neg)
    p = cnml.p_success(torch.arange(10))
    for s in range(10):
        g, n = int((pos == s).sum()), int((neg == s).sum())
        expected = float(Fraction(g + 1, n + g + 2))
        assert p[s].item() == torch.tensor(expected, dtype=torch.float32).item()
    assert torch.equal(cnml.positive_counts, torch.bincount(pos, minlength=10))


def test_incremental_updates_equal_batch_fit():
    pos, neg = _dataset()
    batch = TabularCNML(10).fit(pos, neg)
    inc = TabularCNML(10)
    for chunk in neg.split(20):
        inc.add_negatives(chunk)
    inc.add_positives(pos[:10])
    ids = pos[10:]
    inc.update(torch.cat([ids, neg[:0]]), torch.ones(len(ids)))
    assert torch.equal(inc.negative_counts, batch.negative_counts)
    assert torch.equal(inc.positive_counts, batch.positive_counts)
    mixed = TabularCNML(10)
    ids = torch.cat([pos, neg]).reshape(10, 15)
    labels = torch.cat([torch.ones(len(pos)), torch.zeros(len(neg))]).reshape(10, 15)
    mixed.update(ids, labels)
    assert torch.equal(mixed.p_success(torch.arange(10)), batch.p_success(torch.arange(10)))


def test_refit_replaces_counts():
    pos, neg = _dataset()
    cnml = TabularCNML(10).fit(pos, neg).fit(torch.tensor([1]), torch.tensor([2]))
    assert cnml.positive_counts.sum() == 1 and cnml.negative_counts.sum() == 1


@pytest.mark.parametrize("n", [0, 1, 4, 99])
def test_inverse_counts_on_negatives_only(n):
    cnml = TabularCNML(3)
    cnml.add_negatives(torch.full((n,), 1, dtype=torch.long))
    cnml.add_positives(torch.tensor([2]))
    assert cnml.p_success(torch.tensor([1])).item() == pytest.approx(1 / (n + 2), abs=1e-7)
    assert cnml.p_success(torch.tensor(0)).item() == 0.5  # unseen state


def test_any_leading_shape():
    cnml = TabularCNML(5).fit(torch.tensor([0]), torch.tensor([1, 1]))
    assert cnml.p_success(torch.zeros(2, 3, 4, dtype=torch.long)).shape == (2, 3, 4)
    assert cnml(torch.tensor([[0, 1]])).tolist() == [[pytest.approx(2 / 3), pytest.approx(0.25)]]


def test_state_dict_round_trip():
    pos, neg = _dataset()
    cnml = TabularCNML(10).fit(pos, neg)
    other = TabularCNML(10)
    other.load_state_dict(cnml.state_dict())
    assert torch.equal(other.p_success(torch.arange(10)), cnml.p_success(torch.arange(10)))


def test_with_discretizer_on_continuous_states():
    grid = GridDiscretizer([0.0, 0.0], [1.0, 1.0], bins=2)
    cnml = TabularCNML(discretizer=grid)
    assert cnml.num_states == 4 and cnml.in_features == 2
    cnml.fit(torch.tensor([[0.9, 0.9]]), torch.tensor([[0.1, 0.1], [0.2, 0.3], [0.8, 0.9]]))
    p = cnml.p_success(torch.tensor([[0.05, 0.4], [0.7, 0.6], [0.3, 0.8]]))
    assert torch.allclose(p, torch.tensor([1 / 4, 2 / 4, 1 / 2]))
    with pytest.raises(ValueError, match="x"):
        cnml.p_success(torch.zeros(3, 3))
    with pytest.raises(ValueError, match="num_states"):
        TabularCNML(5, discretizer=grid)


@pytest.mark.parametrize(
    "ids, match",
    [
        (torch.tensor([0, 10]), r"\[0, 10\)"),
        (torch.tensor([-1]), r"\[0, 10\)"),
        (torch.tensor([0.0, 1.0]), "integer"),
        (torch.tensor([True]), "integer"),
    ],
)
def test_bad_ids_raise(ids, match):
    cnml = TabularCNML(10)
    with pytest.raises(ValueError, match=match):
        cnml.p_success(ids)
    with pytest.raises(ValueError, match="negatives"):
        cnml.add_negatives(ids)
    with pytest.raises(ValueError, match="positives"):
        cnml.fit(ids, torch.tensor([1]))


def test_bad_fit_and_update_inputs_raise():
    cnml = TabularCNML(4)
    with pytest.raises(ValueError, match="positives is empty"):
        cnml.fit(torch.tensor([], dtype=torch.long), torch.tensor([1]))
    with pytest.raises(ValueError, match="negatives is empty"):
        cnml.fit(torch.tensor([1]), torch.tensor([], dtype=torch.long))
    with pytest.raises(ValueError, match="labels must be 0 or 1"):
        cnml.update(torch.tensor([1, 2]), torch.tensor([1.0, 0.5]))
    with pytest.raises(ValueError, match="labels must have the shape"):
        cnml.update(torch.tensor([1, 2]), torch.tensor([1]))
    for bad in (0, -3, 2.5):
        with pytest.raises(ValueError, match="num_states"):
            TabularCNML(bad)
    assert cnml.negative_counts.sum() == 0  # failed calls did not count anything
