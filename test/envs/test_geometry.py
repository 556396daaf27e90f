"""Collision sweep, visibility and the exact geodesic maze distance."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from torchrl_mural.envs import PointMazeEnv, get_layout
from torchrl_mural.envs.geometry import (
    GeodesicDistance,
    inside_boxes,
    move_with_walls,
    segment_hits_boxes,
)


def _norm(a, b):
    return math.hypot(a[0] - b[0], a[1] - b[1])


def test_move_stops_at_face_and_slides():
    boxes = torch.tensor([[0.0, -1.0, 1.0, 1.0]])
    # Full speed into the left face: stop exactly on it, keep the tangential motion.
    out = move_with_walls(torch.tensor([-0.2, 0.0]), torch.tensor([0.5, 0.3]), boxes, boundary=4.0)
    assert out[0].item() == 0.0
    assert out[1].item() == pytest.approx(0.3)
    # Sliding along the face does not stick.
    out = move_with_walls(torch.tensor([0.0, 0.0]), torch.tensor([0.0, 0.5]), boxes, boundary=4.0)
    assert out.tolist() == pytest.approx([0.0, 0.5])
    # Moving away from a face is free.
    out = move_with_walls(torch.tensor([0.0, 0.0]), torch.tensor([-0.5, 0.0]), boxes, boundary=4.0)
    assert out.tolist() == pytest.approx([-0.5, 0.0])


def test_no_tunnelling_through_thin_wall_at_full_speed():
    # Thinner than one step; it reaches past the arena like the inflated walls of the layouts (a wall ending exactly
    # on the arena edge would leave a zero-width corridor along the edge).
    boxes = torch.tensor([[0.0, -4.2, 0.05, 4.2]])
    pos = torch.tensor([[-0.01, 0.0]])
    for _ in range(20):
        pos = move_with_walls(pos, torch.tensor([[0.5, 0.5]]), boxes, boundary=4.0)
        assert pos[0, 0].item() <= 0.0


def test_corner_hit_lands_on_boundary_not_inside():
    boxes = torch.tensor([[0.0, 0.0, 1.0, 1.0]])
    pos = move_with_walls(torch.tensor([-0.25, -0.25]), torch.tensor([0.5, 0.5]), boxes, boundary=4.0)
    assert not inside_boxes(pos, boxes)


def test_arena_clipping():
    out = move_with_walls(torch.tensor([3.9, -3.9]), torch.tensor([0.5, -0.5]), torch.zeros(0, 4), boundary=4.0)
    assert out.tolist() == pytest.approx([4.0, -4.0])


def test_segment_touching_is_free_crossing_is_not():
    boxes = torch.tensor([[0.0, 0.0, 1.0, 1.0]])
    assert not segment_hits_boxes(torch.tensor([0.0, -1.0]), torch.tensor([0.0, 2.0]), boxes)  # along a face
    assert not segment_hits_boxes(torch.tensor([-1.0, -1.0]), torch.tensor([0.0, 0.0]), boxes)  # ends at a corner
    assert segment_hits_boxes(torch.tensor([-1.0, 0.5]), torch.tensor([2.0, 0.5]), boxes)


def _exact(layout_name):
    lay = get_layout(layout_name)
    return GeodesicDistance(lay.wall_boxes(torch.float64), lay.goal, lay.boundary)


# Hand-computed shortest paths (box faces at +-0.15 around each wall's centre line).
_ZIGZAG_START = 2 * math.hypot(3 - 4 / 3 - 0.15, 5.15) + 2 * 0.3 + math.hypot(2 * (4 / 3 - 0.15), 4.3)
HAND_VALUES = [
    ("zigzag", (-3.0, -3.0), _ZIGZAG_START),
    ("zigzag", (0.0, 0.0), math.hypot(4 / 3 - 0.15, 2.15) + 0.3 + math.hypot(3 - 4 / 3 - 0.15, 5.15)),
    ("zigzag", (2.0, 0.0), math.hypot(1.0, 3.0)),  # same corridor as the goal: straight line
    ("zigzag", (3.0, 3.0), 0.0),
    ("spiral", (1.0, 1.0), math.hypot(1.5, 0.25)),  # inside the goal pocket
    ("spiral", (1.0, -1.0), math.hypot(1.5, 2.25)),  # sees the goal past the corner (0.15, 0.15)
    ("spiral", (-1.0, -1.0), math.hypot(1.15, 0.85) + 0.3 + math.hypot(0.65, 1.1)),  # around the inner wall's tip
]


@pytest.mark.parametrize("layout, point, expected", HAND_VALUES)
def test_maze_distance_hand_values(layout, point, expected):
    assert _exact(layout)(torch.tensor(point, dtype=torch.float64)).item() == pytest.approx(expected, abs=1e-6)


def test_zigzag_start_value_matches_env():
    env = PointMazeEnv("zigzag")
    assert env.maze_distance(torch.tensor([-3.0, -3.0])).item() == pytest.approx(_ZIGZAG_START, abs=1e-4)


def _grid_dijkstra(layout_name, step=0.05):
    """Brute force: Dijkstra on a 16-neighbour grid graph of free nodes, edges checked against the walls."""
    lay = get_layout(layout_name)
    boxes = lay.wall_boxes(torch.float64)
    n = int(round(2 * lay.boundary / step)) + 1
    axis = torch.linspace(-lay.boundary, lay.boundary, n, dtype=torch.float64)
    grid = torch.stack(torch.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    free = ~inside_boxes(grid, boxes)
    ij = torch.stack(torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij"), -1).reshape(-1, 2)
    offsets = [(1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2)]
    rows, cols, weights = [], [], []
    for di, dj in offsets:
        other = ij + torch.tensor([di, dj])
        ok = (other >= 0).all(-1) & (other < n).all(-1)
        a = torch.nonzero(ok).squeeze(-1)
        b = other[ok][:, 0] * n + other[ok][:, 1]
        ok2 = free[a] & free[b] & ~segment_hits_boxes(grid[a], grid[b], boxes)
        rows.append(a[ok2])
        cols.append(b[ok2])
        weights.append(torch.linalg.vector_norm(grid[a[ok2]] - grid[b[ok2]], dim=-1))
    r, c, w = torch.cat(rows).numpy(), torch.cat(cols).numpy(), torch.cat(weights).numpy()
    graph = coo_matrix((np.concatenate([w, w]), (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(n * n, n * n))
    goal_index = int(torch.linalg.vector_norm(grid - torch.tensor(lay.goal, dtype=torch.float64), dim=-1).argmin())
    dist = dijkstra(graph.tocsr(), indices=goal_index)
    return grid, free, torch.from_numpy(dist)


@pytest.mark.parametrize("layout", ["zigzag", "spiral", "double_sided"])
def test_maze_distance_against_grid_search(layout):
    grid, free, brute = _grid_dijkstra(layout)
    exact = _exact(layout)(grid)
    sel = free & torch.isfinite(brute)
    # The grid path is a real path (never shorter), and a 16-neighbour grid is at most ~2.7% longer plus the
    # detour of corners that are off the grid.
    assert (brute[sel] >= exact[sel] - 1e-9).all()
    assert (brute[sel] <= 1.03 * exact[sel] + 0.15).all()


@pytest.mark.parametrize("layout", ["zigzag", "spiral", "double_sided"])
def test_distance_table_error_is_bounded_and_exact_near_goal(layout):
    env = PointMazeEnv(layout)
    gen = torch.Generator().manual_seed(0)
    xy = torch.rand(20000, 2, generator=gen) * 8 - 4
    xy = xy[~env.is_in_wall(xy)]
    exact = env.maze_distance(xy)
    fast = env._fast_maze_distance(xy)
    assert (fast - exact).abs().max() < 0.03
    near = exact < env.layout.success_distance + 0.05
    near_goal = env.goal_example_positions(500, generator=gen)
    assert torch.equal(env._fast_maze_distance(near_goal) < 0.5, env.maze_distance(near_goal) < 0.5)
    assert torch.allclose(fast[near], exact[near], atol=1e-6)


@pytest.mark.parametrize("layout", ["zigzag", "spiral", "double_sided"])
def test_float32_points_on_wall_faces_have_a_finite_maze_distance(layout):
    # The agent slides along faces, and a float32 position there can sit ~1e-7 inside the inflated box: it is a
    # legal state, so its maze distance (exact, and the env's per-step one) must be finite. Before the visibility
    # margin exceeded float32 rounding, such points next to the spiral's goal got inf (an infinite oracle reward).
    from torchrl_mural.envs import PointMazeEnv
    from torchrl_mural.envs.geometry import inside_boxes

    env = PointMazeEnv(layout)
    boxes = env.layout.wall_boxes()
    t = torch.linspace(0, 1, 101)
    faces = []
    for x0, y0, x1, y1 in boxes.tolist():
        ys, xs = y0 + (y1 - y0) * t, x0 + (x1 - x0) * t
        faces += [
            torch.stack([torch.full_like(t, x0), ys], -1),
            torch.stack([torch.full_like(t, x1), ys], -1),
            torch.stack([xs, torch.full_like(t, y0)], -1),
            torch.stack([xs, torch.full_like(t, y1)], -1),
        ]
    pts = torch.cat(faces).to(torch.float32)
    free = (pts.abs() < env.layout.boundary).all(-1) & ~inside_boxes(pts.double(), boxes.double(), 1e-5)
    pts = pts[free]
    assert len(pts) > 100
    assert torch.isfinite(env.maze_distance(pts)).all()
    assert torch.isfinite(env._fast_maze_distance(pts)).all()
