"""How close a success classifier is to exact CNML on one dataset: the ordering goal > novel > visited, and ranks.

MURAL's reward works when the classifier keeps CNML's ordering: p ≈ 1 on the goal examples, ≈ ½ on states never
visited, ≈ 1/(N+2) on states visited N times. :func:`cnml_fidelity` scores a classifier on a dataset (success
examples + the replay's visited states) against :class:`~torchrl_mural.nml.TabularCNML` on a grid over the state
box, which is exact CNML for that grid (Theorem 1).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from torchrl_mural.data.grid import GridDiscretizer
from torchrl_mural.nml.base import SuccessClassifier, check_features
from torchrl_mural.nml.tabular import TabularCNML

__all__ = ["FidelityBars", "FidelityReport", "cnml_fidelity", "spearman"]


def _average_ranks(x: torch.Tensor) -> torch.Tensor:
    """Ranks 0..n-1 of a 1-D tensor, ties sharing their mean rank (float64)."""
    order = torch.argsort(x, stable=True)
    sorted_x = x[order]
    ranks = torch.empty(len(x), dtype=torch.float64)
    start = torch.ones(len(x), dtype=torch.bool)
    start[1:] = sorted_x[1:] != sorted_x[:-1]
    group = torch.cumsum(start.to(torch.long), 0) - 1  # tie group of each sorted position
    positions = torch.arange(len(x), dtype=torch.float64)
    sums = torch.zeros(int(group[-1]) + 1, dtype=torch.float64).index_add_(0, group, positions)
    sizes = torch.bincount(group).to(torch.float64)
    ranks[order] = (sums / sizes)[group]
    return ranks


def spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    """Spearman's rank correlation of two 1-D tensors (ties get average ranks); NaN if either is constant.

    Examples:
        >>> spearman(torch.tensor([1.0, 2.0, 3.0, 4.0]), torch.tensor([10.0, 20.0, 30.0, 100.0]))
        1.0
        >>> spearman(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([3.0, 2.0, 1.0]))
        -1.0
    """
    a, b = torch.as_tensor(a).flatten(), torch.as_tensor(b).flatten()
    if a.shape != b.shape or len(a) < 2:
        raise ValueError(
            f"spearman needs two 1-D tensors of the same length >= 2, got {tuple(a.shape)} and {tuple(b.shape)}."
        )
    ra, rb = _average_ranks(a), _average_ranks(b)
    ra, rb = ra - ra.mean(), rb - rb.mean()
    denominator = (ra.square().sum() * rb.square().sum()).sqrt()
    return float("nan") if denominator == 0 else round(float((ra * rb).sum() / denominator), 12)


@dataclass
class FidelityReport:
    """Mean success probabilities by region, rank agreement with tabular CNML, and the maps behind them.

    ``grid_*`` tensors are ``[bins_0, bins_1]`` maps over the first two input dims (cell ``[i, j]`` is x-bin ``i``,
    y-bin ``j``), NaN on cells outside the free space. ``tabular`` is the exact-CNML reference fit on the same grid and
    data (score it with :func:`cnml_fidelity` for the reference's own row).
    """

    p_goal: float
    p_frontier: float
    p_unvisited: float
    p_visited: float
    spearman: float
    num_visited_cells: int
    num_frontier_cells: int
    grid_p: torch.Tensor = field(repr=False)
    grid_tabular: torch.Tensor = field(repr=False)
    tabular: TabularCNML = field(repr=False)

    def row(self) -> dict[str, float]:
        """The scalar fields, for a table or a metrics line."""
        return {
            "p_goal": self.p_goal,
            "p_frontier": self.p_frontier,
            "p_unvisited": self.p_unvisited,
            "p_visited": self.p_visited,
            "spearman": self.spearman,
            "visited_cells": self.num_visited_cells,
            "frontier_cells": self.num_frontier_cells,
        }


@dataclass(frozen=True)
class FidelityBars:
    """Issue 18's per-snapshot bars for a classifier's :class:`FidelityReport`, and which of them a report misses.

    The defaults are the issue's acceptance values: p(goal examples) >= 0.9, p(frontier) within [0.3, 0.7],
    p(visited) <= 0.1 and Spearman >= 0.6 against tabular CNML. Scoring the exact-CNML reference
    (``report.tabular``) on them says which bars CNML itself misses on that data, e.g. p(goal) once the agent's own
    visits at the goal are negatives (Theorem 1: (G+1)/(N+G+2) falls with N).

    Examples:
        >>> bars = FidelityBars()
        >>> bars.failed({"p_goal": 0.99, "p_frontier": 0.22, "p_visited": 0.01, "spearman": 0.88})
        ['frontier']
        >>> bars.failed({"p_goal": 0.31, "p_frontier": 0.5, "p_visited": 0.02, "spearman": float("nan")})
        ['goal', 'spearman']
    """

    min_goal: float = 0.9
    frontier_range: tuple[float, float] = (0.3, 0.7)
    max_visited: float = 0.1
    min_spearman: float = 0.6

    def failed(self, row: "FidelityReport | dict[str, float]") -> list[str]:
        """The names of the bars ``row`` misses (``goal``, ``frontier``, ``visited``, ``spearman``); NaN misses.

        Args:
            row (FidelityReport or dict): a report, or its :meth:`FidelityReport.row` (e.g. a csv row, as floats).
        """
        values = row.row() if isinstance(row, FidelityReport) else row
        try:
            goal, frontier, visited, rank = (
                float(values[k]) for k in ("p_goal", "p_frontier", "p_visited", "spearman")
            )
        except KeyError as err:
            raise KeyError(f"row needs p_goal, p_frontier, p_visited and spearman; it lacks {err}.") from None
        low, high = self.frontier_range
        checks = {
            "goal": goal >= self.min_goal,
            "frontier": low <= frontier <= high,
            "visited": visited <= self.max_visited,
            "spearman": rank >= self.min_spearman,
        }
        return [name for name, ok in checks.items() if not ok]  # NaN compares False: a missing value misses


def cnml_fidelity(
    classifier: SuccessClassifier,
    success_examples: torch.Tensor,
    visited: torch.Tensor,
    *,
    low,
    high,
    bins: int = 50,
    free: Callable[[torch.Tensor], torch.Tensor] | None = None,
    num_visited_points: int = 1024,
    generator: torch.Generator | None = None,
) -> FidelityReport:
    """Score ``classifier`` against exact (tabular) CNML on success examples + visited states.

    The tabular reference counts ``visited`` and ``success_examples`` on a ``bins``-per-dim grid over
    ``[low, high]`` and gives each cell ``(G + 1) / (N + G + 2)``. Regions: *goal* = the success examples;
    *visited* = ``num_visited_points`` of the visited states (drawn with replacement); *unvisited* = centres of free
    cells that hold neither a visited state nor a success example; *frontier* = those of them next to a visited
    cell (8-neighbourhood on the grid, walls ignored). The Spearman rank correlation is taken over the centres of
    all free cells. The classifier is queried once, on every point together (meta-NML draws one adaptation
    minibatch per call).

    Args:
        classifier (SuccessClassifier): any fitted classifier taking ``[..., d]`` states.
        success_examples (Tensor): ``[G, d]`` goal examples.
        visited (Tensor): ``[N, d]`` visited states (e.g. the whole replay buffer).

    Keyword Args:
        low, high: the state box (numbers or ``d`` numbers), e.g. the observation spec's bounds.
        bins (int): grid cells per dimension (the pictures' resolution). Defaults to ``50``.
        free (callable, optional): ``[n, d] -> [n]`` bool, True where a state is legal (not in a wall);
            all cells by default.
        num_visited_points (int): visited states scored. Defaults to ``1024``.
        generator (torch.Generator, optional): for the draw of the visited states.

    Returns:
        :class:`FidelityReport`.

    Examples:
        >>> from torchrl_mural.nml import TabularCNML
        >>> from torchrl_mural.data import GridDiscretizer
        >>> goal, visited = torch.full((20, 2), 0.9), torch.rand(500, 2) * 0.4
        >>> exact = TabularCNML(discretizer=GridDiscretizer([0.0, 0.0], [1.0, 1.0], 10)).fit(goal, visited)
        >>> report = cnml_fidelity(exact, goal, visited, low=0.0, high=1.0, bins=10)
        >>> report.spearman, round(report.p_unvisited, 2), report.p_goal > 0.9 > 0.1 > report.p_visited
        (1.0, 0.5, True)
    """
    d = success_examples.shape[-1] if success_examples.ndim else 0
    success_examples = check_features(success_examples, d, "success_examples").reshape(-1, d)
    visited = check_features(visited, d, "visited").reshape(-1, d)
    if len(success_examples) == 0 or len(visited) == 0:
        raise ValueError("success_examples and visited must both be non-empty.")
    low, high = (torch.as_tensor(v, dtype=torch.float64).flatten() for v in (low, high))
    grid = GridDiscretizer(
        low.expand(d) if low.numel() == 1 else low, high.expand(d) if high.numel() == 1 else high, bins
    )
    if grid.in_features != d:
        raise ValueError(f"low/high must describe a {d}-dim box (the states' dim), got a {grid.in_features}-dim one.")
    if d != 2:
        raise ValueError(f"cnml_fidelity grids 2-D states (the mazes), got {d}-dim states; project to (x, y) first.")
    tabular = TabularCNML(discretizer=grid).fit(success_examples, visited)
    centres = grid.cell_centers().to(visited.dtype)
    free_cells = torch.ones(len(centres), dtype=torch.bool) if free is None else free(centres).reshape(-1).bool()
    visited_cells = tabular.negative_counts > 0
    goal_cells = tabular.positive_counts > 0
    shape = tuple(grid.bins.tolist())
    seen = visited_cells.reshape(shape).to(torch.float32)[None, None]
    near_visit = torch.nn.functional.max_pool2d(seen, 3, stride=1, padding=1).reshape(-1) > 0
    unvisited = free_cells & ~visited_cells & ~goal_cells
    frontier = unvisited & near_visit

    pick = torch.randint(len(visited), (num_visited_points,), generator=generator)
    points = torch.cat([success_examples, visited[pick], centres])
    with torch.no_grad():
        p = classifier.p_success(points).to(torch.float64)
    p_goal, p_visited = (
        p[: len(success_examples)],
        p[len(success_examples) : len(success_examples) + num_visited_points],
    )
    p_cells = p[len(success_examples) + num_visited_points :]
    p_tab = tabular.p_success(centres).to(torch.float64)

    def mean(values: torch.Tensor) -> float:
        return float(values.mean()) if len(values) else float("nan")

    nan = torch.tensor(float("nan"), dtype=torch.float64)
    return FidelityReport(
        p_goal=mean(p_goal),
        p_frontier=mean(p_cells[frontier]),
        p_unvisited=mean(p_cells[unvisited]),
        p_visited=mean(p_visited),
        spearman=spearman(p_cells[free_cells], p_tab[free_cells]),
        num_visited_cells=int(visited_cells.sum()),
        num_frontier_cells=int(frontier.sum()),
        grid_p=torch.where(free_cells, p_cells, nan).reshape(shape),
        grid_tabular=torch.where(free_cells, p_tab, nan).reshape(shape),
        tabular=tabular,
    )
