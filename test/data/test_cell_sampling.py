"""The capped-count draw of visited states (``negatives_cell_size``): each cell in proportion to min(visits, cap)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

import torchrl_mural.data.cell_sampling as cell_sampling
from torchrl_mural.data import GridDiscretizer, capped_cell_indices
from torchrl_mural.nml import TabularCNML
from torchrl_mural.training import ClassifierTrainer


def _generator(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _three_cells() -> torch.Tensor:
    """Cells of side 1 holding 900, 90 and 10 visits (rows 0-899, 900-989, 990-999), jittered inside the cell."""
    points = torch.cat([torch.full((900, 2), 0.5), torch.full((90, 2), 2.5), torch.full((10, 2), -1.5)])
    return points + 0.4 * (torch.rand(points.shape, generator=_generator(1)) - 0.5)


def _shares(index: torch.Tensor) -> torch.Tensor:
    return torch.stack(
        [(index < 900).float().mean(), ((index >= 900) & (index < 990)).float().mean(), (index >= 990).float().mean()]
    )


@pytest.mark.parametrize(
    "cap_quantile, expected",
    [
        (0.0, (1 / 3, 1 / 3, 1 / 3)),  # cap = 10 visits: every cell equal
        (0.5, (90 / 190, 90 / 190, 10 / 190)),  # cap = the median, 90: the big cell capped, the small one kept
        (1.0, (0.9, 0.09, 0.01)),
    ],  # no cap: every visit equal (the uniform draw)
)
def test_cells_are_drawn_in_proportion_to_their_capped_counts(cap_quantile, expected):
    index = capped_cell_indices(_three_cells(), 40_000, 1.0, cap_quantile, generator=_generator())
    assert torch.allclose(_shares(index), torch.tensor(expected), atol=0.012)


def test_rows_within_a_cell_are_drawn_uniformly():
    index = capped_cell_indices(_three_cells(), 30_000, 1.0, 0.0, generator=_generator())
    rows_c = torch.bincount(index[index >= 990] - 990, minlength=10)  # ~1000 draws of each of cell C's 10 rows
    assert rows_c.min() > 800 and rows_c.max() < 1200


def test_fast_key_path_agrees_with_the_row_wise_reference(monkeypatch):
    points = torch.randn(5000, 3) * 2
    fast = capped_cell_indices(points, 4096, 0.3, 0.5, generator=_generator(3))
    monkeypatch.setattr(cell_sampling, "_MAX_CELL_KEYS", 0.0)  # force torch.unique(dim=0)
    reference = capped_cell_indices(points, 4096, 0.3, 0.5, generator=_generator(3))
    assert torch.equal(fast, reference)


@pytest.mark.parametrize(
    "points, num_samples, cell_size, cap_quantile, match",
    [
        (torch.zeros(0, 2), 4, 0.5, 0.5, "non-empty"),
        (torch.zeros(5), 4, 0.5, 0.5, r"\[n, d\]"),
        (torch.zeros(5, 2), 0, 0.5, 0.5, "num_samples"),
        (torch.zeros(5, 2), 4, 0.0, 0.5, "cell_size"),
        (torch.zeros(5, 2), 4, 0.5, 1.5, "cap_quantile"),
    ],
)
def test_bad_input_names_the_argument(points, num_samples, cell_size, cap_quantile, match):
    with pytest.raises(ValueError, match=match):
        capped_cell_indices(points, num_samples, cell_size, cap_quantile)


def test_trainer_keeps_the_goal_first_while_the_agent_sits_there():
    # Tabular CNML: 150 success examples in the goal cell; the agent spent 5000 steps there and visited 99 other
    # cells 20 times each. Drawn uniformly over the visits, the goal cell gets ~72 % of 1024 negatives and its p
    # falls below the 1/2 of a never-visited cell; with the count capped at the median (20) it gets ~1 %, p ≈ 0.9.
    grid = GridDiscretizer(torch.tensor([0.0, 0.0]), torch.tensor([10.0, 10.0]), 10)
    goal = torch.full((150, 2), 9.5)
    centres = (
        torch.stack(torch.meshgrid(torch.arange(10.0), torch.arange(10.0), indexing="ij"), -1).reshape(-1, 2) + 0.5
    )
    others = centres[(centres != 9.5).any(-1)].repeat_interleave(20, 0)
    visited = torch.cat([torch.full((5000, 2), 9.5), others])
    p_goal = {}
    for cell in (None, 1.0):
        rb = TensorDictReplayBuffer(storage=LazyTensorStorage(len(visited)))
        rb.extend(TensorDict({"observation": visited}, batch_size=[len(visited)]))
        torch.manual_seed(0)
        trainer = ClassifierTrainer(
            TabularCNML(discretizer=grid), goal, rb, negatives_per_fit=1024, fit_steps=None, negatives_cell_size=cell
        )
        trainer.step(epoch=0)
        p_goal[cell] = float(trainer.classifier.p_success(goal[:1]))
    assert p_goal[None] < 0.3 < 0.5 < 0.85 < p_goal[1.0]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"negatives_cell_size": 0.0}, "negatives_cell_size"),
        ({"negatives_cell_size": 0.5, "negatives_per_fit": None}, "negatives_per_fit"),
        ({"negatives_cell_size": 0.5, "negatives_cap_quantile": -0.1}, "negatives_cap_quantile"),
    ],
)
def test_trainer_rejects_bad_cell_arguments(kwargs, match):
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    with pytest.raises(ValueError, match=match):
        ClassifierTrainer(
            TabularCNML(discretizer=GridDiscretizer(torch.zeros(2), torch.ones(2), 2)), torch.rand(5, 2), rb, **kwargs
        )
