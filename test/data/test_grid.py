"""GridDiscretizer: binning rule, clipping, row-major ids, centres, validation."""

from __future__ import annotations

import pytest
import torch

from torchrl_mural.data import GridDiscretizer


def test_ids_follow_floor_rule_and_row_major_order():
    grid = GridDiscretizer([0.0, -1.0], [2.0, 1.0], bins=(4, 5))
    states = torch.rand(200, 2) * torch.tensor([2.0, 2.0]) + torch.tensor([0.0, -1.0])
    ix = torch.floor(states[:, 0] / 0.5).long().clamp(0, 3)
    iy = torch.floor((states[:, 1] + 1.0) / 0.4).long().clamp(0, 4)
    assert torch.equal(grid(states), ix * 5 + iy)
    assert grid.num_cells == 20 and grid.in_features == 2


def test_clips_outside_and_upper_edge_into_border_cells():
    grid = GridDiscretizer(0.0, 1.0, bins=(3, 3))
    states = torch.tensor([[1.0, 1.0], [-7.0, 0.5], [0.5, 9.0], [0.0, 0.0]])
    assert grid(states).tolist() == [8, 1, 5, 0]


def test_leading_shape_and_centres_round_trip():
    grid = GridDiscretizer([-1.0, 0.0, 2.0], [1.0, 3.0, 4.0], bins=(2, 3, 4))
    centres = grid.cell_centers()
    assert centres.shape == (24, 3)
    assert torch.equal(grid(centres), torch.arange(24))
    assert grid(centres.reshape(4, 6, 3)).shape == (4, 6)
    assert torch.allclose(centres[0], torch.tensor([-0.5, 0.5, 2.25]))


def test_state_dict_round_trip():
    grid = GridDiscretizer([0.0, 0.0], [1.0, 2.0], bins=(3, 7))
    other = GridDiscretizer([5.0, 5.0], [6.0, 6.0], bins=(3, 7))
    other.load_state_dict(grid.state_dict())
    x = torch.rand(50, 2) * 2
    assert torch.equal(other(x), grid(x))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(low=[0.0, 0.0], high=[1.0, 0.0], bins=3), "high"),
        (dict(low=[0.0, 0.0], high=[1.0, 1.0], bins=0), "bins"),
        (dict(low=[0.0, 0.0], high=[1.0, 1.0], bins=2.5), "bins"),
        (dict(low=[0.0, float("nan")], high=[1.0, 1.0], bins=3), "low"),
        (dict(low=[0.0, 0.0, 0.0], high=[1.0, 1.0], bins=3), "high"),
    ],
)
def test_bad_construction_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GridDiscretizer(**kwargs)


def test_bad_states_raise():
    grid = GridDiscretizer([0.0, 0.0], [1.0, 1.0], bins=4)
    with pytest.raises(ValueError, match="states"):
        grid(torch.zeros(5, 3))
    with pytest.raises(ValueError, match="non-finite"):
        grid(torch.tensor([[0.1, float("nan")]]))
