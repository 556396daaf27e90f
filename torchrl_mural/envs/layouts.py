"""Point-maze layouts as data: wall segments, start, goal, goal-example region and hidden sparse goals.

Geometry follows the authors' multiworld ``Point2D`` mazes (see ``docs/deviations.md``): each wall is a centre-line
segment inflated by the ball radius (0.15) into an axis-aligned box; the arena is ``[-4, 4]^2``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import torch

__all__ = ["MazeLayout", "LAYOUTS", "register_layout", "get_layout", "available_layouts"]

Point = tuple[float, float]
Segment = tuple[Point, Point]


@dataclass(frozen=True)
class MazeLayout:
    """A 2-D maze: axis-aligned wall segments, a start, a goal, and where success examples are drawn.

    Args:
        name (str): the layout's name.
        walls (sequence of ((x0, y0), (x1, y1))): wall centre-line segments; each must be horizontal or vertical
            (a point segment makes a square pillar). They are inflated by ``ball_radius`` into boxes.
        start (tuple): the start position.
        goal (tuple): the goal position: maze distances and success are measured to it.

    Keyword Args:
        goal_example_low / goal_example_high (tuple, optional): a box from which goal examples are drawn uniformly
            (the double-sided maze). When unset, examples are drawn in a disc of ``goal_example_radius`` around
            the goal, like the authors' generator (states within 0.05 of the goal).
        goal_example_radius (float): see above. Defaults to ``0.05``.
        hidden_goals (sequence of points): hidden sparse-reward centres (the double-sided maze). Defaults to none.
        hidden_goal_radius (float): radius of the hidden reward regions. Defaults to ``0.3``.
        boundary (float): the arena is ``[-boundary, boundary]^2``. Defaults to ``4.0``.
        ball_radius (float): wall inflation. Defaults to ``0.15``.
        success_distance (float): success when the maze distance is below this. Defaults to ``0.5``.

    Examples:
        >>> layout = MazeLayout("corridor", walls=[((0.0, -4.0), (0.0, 2.0))], start=(-3.0, -3.0), goal=(3.0, -3.0))
        >>> layout.wall_boxes().shape
        torch.Size([1, 4])
    """

    name: str
    walls: tuple[Segment, ...]
    start: Point
    goal: Point
    goal_example_low: Point | None = None
    goal_example_high: Point | None = None
    goal_example_radius: float = 0.05
    hidden_goals: tuple[Point, ...] = field(default_factory=tuple)
    hidden_goal_radius: float = 0.3
    boundary: float = 4.0
    ball_radius: float = 0.15
    success_distance: float = 0.5

    def __post_init__(self) -> None:
        walls = tuple((tuple(map(float, a)), tuple(map(float, b))) for a, b in self.walls)
        for (x0, y0), (x1, y1) in walls:
            if x0 != x1 and y0 != y1:
                raise ValueError(
                    f"walls must be axis-aligned segments, got (({x0}, {y0}), ({x1}, {y1})) in layout {self.name!r}."
                )
        object.__setattr__(self, "walls", walls)
        object.__setattr__(self, "hidden_goals", tuple(tuple(map(float, g)) for g in self.hidden_goals))
        if (self.goal_example_low is None) != (self.goal_example_high is None):
            raise ValueError("goal_example_low and goal_example_high must be given together.")
        boxes = self.wall_boxes(torch.float64)
        for label, point in (("start", self.start), ("goal", self.goal)):
            if max(abs(point[0]), abs(point[1])) > self.boundary:
                raise ValueError(f"{label} {point} lies outside the arena [-{self.boundary}, {self.boundary}]^2.")
            p = torch.tensor(point, dtype=torch.float64)
            if len(boxes) and ((p > boxes[:, :2]) & (p < boxes[:, 2:])).all(-1).any():
                raise ValueError(f"{label} {point} lies inside a wall of layout {self.name!r}.")

    def wall_boxes(self, dtype: torch.dtype = torch.float32, device: torch.device | str | None = None) -> torch.Tensor:
        """Inflated walls as boxes ``[W, 4]`` of ``(x_min, y_min, x_max, y_max)``."""
        r = self.ball_radius
        rows = [
            (min(x0, x1) - r, min(y0, y1) - r, max(x0, x1) + r, max(y0, y1) + r) for (x0, y0), (x1, y1) in self.walls
        ]
        return torch.tensor(rows, dtype=dtype, device=device).reshape(-1, 4)


LAYOUTS: dict[str, MazeLayout] = {}


def register_layout(layout: MazeLayout) -> MazeLayout:
    """Make ``layout`` available by name to :class:`~torchrl_mural.envs.PointMazeEnv` and the configs."""
    LAYOUTS[layout.name] = layout
    return layout


def available_layouts() -> list[str]:
    return sorted(LAYOUTS)


def get_layout(layout: str | MazeLayout) -> MazeLayout:
    """Resolve a registered name or pass a :class:`MazeLayout` through."""
    if isinstance(layout, MazeLayout):
        return layout
    if layout not in LAYOUTS:
        raise ValueError(f"Unknown maze layout {layout!r}; available layouts: {available_layouts()}.")
    return LAYOUTS[layout]


def _segments(rows: Sequence[tuple[float, float, float, float]]) -> tuple[Segment, ...]:
    return tuple(((x0, y0), (x1, y1)) for x0, y0, x1, y1 in rows)


# Zigzag ("medium-maze"): two vertical walls, passage above the left one and below the right one.
register_layout(
    MazeLayout(
        "zigzag",
        walls=_segments([(-4 / 3, -4.0, -4 / 3, 2.0), (4 / 3, -2.0, 4 / 3, 4.0)]),
        start=(-3.0, -3.0),
        goal=(3.0, 3.0),
    )
)

# Spiral ("hard-maze"): the route winds inwards to a pocket that holds the goal.
register_layout(
    MazeLayout(
        "spiral",
        walls=_segments(
            [
                (-4.0, -2.0, 2.0, -2.0),
                (2.0, -2.0, 2.0, 2.0),
                (-2.0, 2.0, 2.0, 2.0),
                (-2.0, 0.0, -2.0, 2.0),
                (-2.0, 0.0, 0.0, 0.0),
            ]
        ),
        start=(-3.0, -3.0),
        goal=(-0.5, 1.25),
    )
)

# Double-sided ("double-medium-maze"): success examples at the far left, five hidden sparse rewards at the right.
# Deviation: the authors re-sample the goal in the example box at every reset; we keep one fixed goal (the box
# centre) for the distance and success metrics and draw the goal examples from the same box.
register_layout(
    MazeLayout(
        "double_sided",
        walls=_segments(
            [(-2.4, -3.0, -2.4, 4.0), (-0.8, -4.0, -0.8, 3.0), (0.8, -3.0, 0.8, 4.0), (2.4, -4.0, 2.4, 3.0)]
        ),
        start=(0.0, 0.0),
        goal=(-3.2, 3.0),
        goal_example_low=(-3.4, 2.8),
        goal_example_high=(-3.0, 3.2),
        hidden_goals=((2.75, -0.5), (3.75, -0.5), (2.75, 0.5), (3.75, 0.5), (3.25, 0.0)),
    )
)

# No walls, for tests and sanity checks.
register_layout(MazeLayout("open", walls=(), start=(-3.0, -3.0), goal=(3.0, 3.0)))
