"""The CNML fidelity measure: regions, ranks against exact tabular CNML, bad input."""

from __future__ import annotations

import math

import pytest
import torch

from torchrl_mural.data import GridDiscretizer
from torchrl_mural.nml import SuccessClassifier, TabularCNML
from torchrl_mural.training.fidelity import FidelityBars, cnml_fidelity, spearman


class _Constant(SuccessClassifier):
    def fit(self, positives, negatives, **kwargs):
        return self

    def p_success(self, x):
        return torch.full(x.shape[:-1], 0.3)


def _data():
    g = torch.Generator().manual_seed(0)
    goal = torch.rand(30, 2, generator=g) * 0.1 + 0.85
    visited = torch.rand(400, 2, generator=g) * 0.3
    return goal, visited


def test_exact_cnml_on_the_same_grid_scores_perfectly():
    goal, visited = _data()
    exact = TabularCNML(discretizer=GridDiscretizer([0.0, 0.0], [1.0, 1.0], 10)).fit(goal, visited)
    report = cnml_fidelity(exact, goal, visited, low=0.0, high=1.0, bins=10)
    assert report.spearman == 1.0
    assert report.p_unvisited == 0.5 and report.p_frontier == 0.5  # Theorem 1 on an empty cell
    assert report.p_goal > 0.8 and report.p_visited < 0.1
    # the visited block is 3x3 cells; its frontier ring is the 7 free cells around it inside the box
    assert report.num_visited_cells == 9 and report.num_frontier_cells == 7
    assert report.grid_p.shape == (10, 10) and torch.equal(report.grid_p, report.grid_tabular)


def test_free_mask_and_a_constant_classifier():
    goal, visited = _data()
    wall = lambda xy: ~((xy[:, 0] > 0.5) & (xy[:, 0] < 0.6))  # noqa: E731  # one column of wall cells
    report = cnml_fidelity(_Constant(), goal, visited, low=0.0, high=1.0, bins=10, free=wall)
    assert math.isnan(report.spearman)  # no ranking at all
    assert report.p_goal == pytest.approx(0.3) and report.p_unvisited == pytest.approx(0.3)
    assert torch.isnan(report.grid_p[5]).all() and not torch.isnan(report.grid_p[4]).any()


def test_spearman_averages_ties_and_rejects_mismatched_input():
    assert spearman(torch.tensor([1.0, 1.0, 2.0]), torch.tensor([0.0, 0.0, 5.0])) == 1.0
    assert spearman(torch.tensor([1.0, 2.0, 3.0, 4.0]), torch.tensor([1.0, 3.0, 2.0, 4.0])) == pytest.approx(0.8)
    with pytest.raises(ValueError, match="same length"):
        spearman(torch.ones(3), torch.ones(4))


def test_bad_input_names_the_argument():
    goal, visited = _data()
    with pytest.raises(ValueError, match="visited"):
        cnml_fidelity(_Constant(), goal, visited[:, :1], low=0.0, high=1.0)
    with pytest.raises(ValueError, match="2-D states"):
        cnml_fidelity(_Constant(), torch.rand(5, 3), torch.rand(9, 3), low=0.0, high=1.0)
    with pytest.raises(ValueError, match="non-empty"):
        cnml_fidelity(_Constant(), goal, visited[:0], low=0.0, high=1.0)


def test_bars_name_what_a_report_misses_and_exact_cnml_misses_the_goal_bar_once_the_goal_is_visited():
    bars = FidelityBars()
    goal, visited = _data()
    goal = goal.repeat(3, 1)  # ~22 examples per goal cell: (G+1)/(G+2) > 0.9
    grid = GridDiscretizer([0.0, 0.0], [1.0, 1.0], 10)
    before = cnml_fidelity(TabularCNML(discretizer=grid).fit(goal, visited), goal, visited, low=0.0, high=1.0, bins=10)
    assert bars.failed(before) == []  # Theorem 1's ordering before the goal is visited: every bar met
    # the agent now sits at the goal: its visits there are negatives, and exact CNML's p(goal) falls under 0.9
    at_goal = torch.cat([visited, goal.repeat(2, 1)])  # N = 2G in the goal cells
    after = cnml_fidelity(TabularCNML(discretizer=grid).fit(goal, at_goal), goal, at_goal, low=0.0, high=1.0, bins=10)
    assert "goal" in bars.failed(after) and after.p_goal < 0.5
    row = {"p_goal": 0.95, "p_frontier": 0.71, "p_visited": 0.1, "spearman": 0.6}
    assert bars.failed(row) == ["frontier"] and FidelityBars(frontier_range=(0.3, 0.8)).failed(row) == []
    assert bars.failed({**row, "p_frontier": float("nan")}) == ["frontier"]  # a missing region misses its bar
    with pytest.raises(KeyError, match="spearman"):
        bars.failed({"p_goal": 1.0, "p_frontier": 0.5, "p_visited": 0.0})
