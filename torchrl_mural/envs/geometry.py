"""Vectorised geometry of axis-aligned box walls: continuous collision, visibility and exact geodesic distance.

Everything works on tensors with any leading shape and never loops in Python over points.
"""

from __future__ import annotations

import math

import torch
from scipy.ndimage import distance_transform_edt

__all__ = ["move_with_walls", "inside_boxes", "segment_hits_boxes", "GeodesicDistance", "DistanceTable", "disc_samples"]

_INF = float("inf")


def _slab(p: torch.Tensor, d: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Parameter interval of the segment ``p + t d`` inside the *open* boxes, per axis.

    ``p, d``: ``[..., 1, 2]``; ``lo, hi``: ``[W, 2]``. Returns ``t_min, t_max`` of shape ``[..., W, 2]``: the segment
    is strictly inside box w along axis i for ``t_min < t < t_max``. Along an axis where ``d == 0`` the interval is
    everything (point strictly between the faces) or nothing (on or outside a face): touching a face is free, so a
    point can slide along a wall.
    """
    moving = d != 0
    safe_d = torch.where(moving, d, torch.ones_like(d))
    t1 = (lo - p) / safe_d
    t2 = (hi - p) / safe_d
    inside = (p > lo) & (p < hi)
    t_min = torch.where(moving, torch.minimum(t1, t2), torch.where(inside, -_INF, _INF))
    t_max = torch.where(moving, torch.maximum(t1, t2), torch.where(inside, _INF, -_INF))
    return t_min, t_max


def inside_boxes(xy: torch.Tensor, boxes: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
    """Whether each point of ``xy [..., 2]`` lies strictly inside any box shrunk by ``margin``; shape ``[...]``."""
    if boxes.numel() == 0:
        return torch.zeros(xy.shape[:-1], dtype=torch.bool, device=xy.device)
    p = xy.unsqueeze(-2)
    return ((p > boxes[:, :2] + margin) & (p < boxes[:, 2:] - margin)).all(-1).any(-1)


def segment_hits_boxes(a: torch.Tensor, b: torch.Tensor, boxes: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
    """Whether the segment ``a -> b`` passes through the interior of any box (shrunk by ``margin``).

    ``a`` and ``b`` broadcast against each other, with the point dimension last. Returns a bool tensor of the
    broadcast leading shape. Segments that only touch a box (run along a face, or through a corner) do not hit it.
    """
    a, b = torch.broadcast_tensors(a, b)
    if boxes.numel() == 0:
        return torch.zeros(a.shape[:-1], dtype=torch.bool, device=a.device)
    t_min, t_max = _slab(a.unsqueeze(-2), (b - a).unsqueeze(-2), boxes[:, :2] + margin, boxes[:, 2:] - margin)
    t_enter = t_min.amax(-1)
    t_exit = t_max.amin(-1)
    return ((t_enter < t_exit) & (t_enter < 1) & (t_exit > 0)).any(-1)


def move_with_walls(
    position: torch.Tensor, delta: torch.Tensor, boxes: torch.Tensor, boundary: float, max_contacts: int = 3
) -> torch.Tensor:
    """Move points by ``delta`` inside ``[-boundary, boundary]^2`` without entering or crossing any wall box.

    The motion is continuous: the segment is swept against every box, the point stops at the first face it meets
    (its normal coordinate is set exactly onto the face, so it can never end up inside), and the remaining motion
    slides along that face. With axis-aligned boxes a point has at most two independent contacts per step;
    ``max_contacts`` bounds the loop (remaining motion after it is dropped).

    A cheap broad phase (does the motion's bounding box overlap a wall?) selects the few points that may touch a
    wall; only those go through the sweep, so the cost stays near a plain addition for most steps.

    Deviation from the authors' code, which clamps each wall's overlap per wall and clips to the arena at the end:
    the sweep gives the same result away from corners and never tunnels through a wall at full speed.

    Args:
        position (Tensor): ``[..., 2]`` current positions (in free space).
        delta (Tensor): ``[..., 2]`` desired displacement.
        boxes (Tensor): ``[W, 4]`` boxes ``(x_min, y_min, x_max, y_max)``.
        boundary (float): half-width of the square arena.

    Returns:
        Tensor ``[..., 2]``: new positions.
    """
    # The arena is convex, so clipping the target first keeps the whole segment inside it.
    target = (position + delta).clamp(-boundary, boundary)
    if boxes.numel() == 0:
        return target
    shape = position.shape
    position, target = position.reshape(-1, 2), target.reshape(-1, 2)
    low, high = torch.minimum(position, target), torch.maximum(position, target)
    x0, y0, x1, y1 = boxes.unbind(-1)
    # Open overlap test: a motion whose bounding box only touches a box (sliding along a face, leaving it) cannot
    # enter it, so only motions reaching into a box's interior need the sweep.
    near = ((low[:, :1] < x1) & (high[:, :1] > x0) & (low[:, 1:] < y1) & (high[:, 1:] > y0)).any(-1)
    index = near.nonzero().squeeze(-1)
    if index.numel() == 0:
        return target.reshape(shape)
    swept = _sweep(position[index], target[index] - position[index], boxes, max_contacts)
    return target.index_copy(0, index, swept).reshape(shape)


def _sweep(position: torch.Tensor, delta: torch.Tensor, boxes: torch.Tensor, max_contacts: int) -> torch.Tensor:
    """The narrow phase of :func:`move_with_walls` on ``[K, 2]`` points."""
    lo, hi = boxes[:, :2], boxes[:, 2:]
    for _ in range(max_contacts):
        t_min, t_max = _slab(position.unsqueeze(-2), delta.unsqueeze(-2), lo, hi)
        t_enter, entry_axis = t_min.max(-1)  # [K, W]
        t_exit = t_max.amin(-1)
        hits = (t_enter < t_exit) & (t_enter < 1) & (t_exit > 0)
        t_hit = torch.where(hits, t_enter.clamp_min(0), torch.full_like(t_enter, _INF))
        t_first, wall = t_hit.min(-1)  # [K]
        hit = torch.isfinite(t_first)
        if not bool(hit.any()):
            break
        t = torch.where(hit, t_first, torch.ones_like(t_first)).unsqueeze(-1)
        axis = entry_axis.gather(-1, wall.unsqueeze(-1))  # [K, 1]
        normal = torch.nn.functional.one_hot(axis.squeeze(-1), 2).bool() & hit.unsqueeze(-1)  # [K, 2]
        # The face met: the near face in the direction of motion.
        face = torch.where(delta > 0, lo[wall], hi[wall])
        new_position = torch.where(normal, face, position + t * delta)
        delta = torch.where(normal, torch.zeros_like(delta), (1 - t) * delta)
        delta = torch.where(hit.unsqueeze(-1), delta, torch.zeros_like(delta))
        position = new_position
    return position + delta


class GeodesicDistance:
    """Exact shortest-path distance to a goal around box obstacles in a square arena.

    Shortest paths among convex polygonal obstacles in a convex arena bend only at obstacle corners, so the distance
    is ``min(|p - g|`` if ``g`` is visible, ``min_v |p - v| + D(v))`` over visible corners ``v``, where ``D`` comes
    from Dijkstra on the corner visibility graph. Corners outside the arena or inside another box are dropped.

    This replaces the authors' hand-written per-maze Manhattan formulas (one of which has a bug, see
    ``docs/deviations.md``): it is the true Euclidean geodesic for every layout, including user-defined ones.

    Args:
        boxes (Tensor): ``[W, 4]`` wall boxes.
        goal (sequence of two floats): the target.
        boundary (float): half-width of the arena.

    Examples:
        >>> boxes = torch.tensor([[-0.5, -4.0, 0.5, 2.0]])
        >>> geo = GeodesicDistance(boxes, goal=(2.0, 0.0), boundary=4.0)
        >>> float(geo(torch.tensor([1.0, 0.0])))
        1.0
    """

    # Visibility is tested against boxes shrunk by this margin, so segments grazing a face or corner count as free.
    # It must exceed float32 rounding at the arena's scale (ulp(4) = 4.8e-7): the env's float32 positions that slid
    # onto a face can sit that far inside it, and with a 1e-9 margin they were "in the wall" -- an infinite maze
    # distance (hence an infinite oracle reward) for a legal state next to the spiral's goal.
    _margin = 1e-5

    def __init__(self, boxes: torch.Tensor, goal, boundary: float, *, chunk_size: int = 8192) -> None:
        self.boxes = boxes.detach().to(torch.float64, copy=True).reshape(-1, 4)
        self.goal = torch.as_tensor(goal, dtype=torch.float64).reshape(2)
        self.boundary = float(boundary)
        self.chunk_size = chunk_size
        b = self.boxes
        corners = torch.cat(
            [
                torch.stack([b[:, 0], b[:, 1]], -1),
                torch.stack([b[:, 0], b[:, 3]], -1),
                torch.stack([b[:, 2], b[:, 1]], -1),
                torch.stack([b[:, 2], b[:, 3]], -1),
            ]
        )
        keep = (corners.abs() <= self.boundary + 1e-12).all(-1) & ~inside_boxes(corners, self.boxes, self._margin)
        corners = corners[keep]
        # Node 0 is the goal; Floyd-Warshall on a few dozen nodes is instant.
        nodes = torch.cat([self.goal[None], corners])
        visible = ~segment_hits_boxes(nodes[:, None], nodes[None, :], self.boxes, self._margin)
        length = torch.linalg.vector_norm(nodes[:, None] - nodes[None, :], dim=-1)
        dist = torch.where(visible, length, torch.full_like(length, _INF))
        for k in range(len(nodes)):
            dist = torch.minimum(dist, dist[:, k : k + 1] + dist[k : k + 1, :])
        self.nodes = nodes
        self.node_distance = dist[:, 0]  # distance from each node to the goal

    def __call__(self, xy: torch.Tensor) -> torch.Tensor:
        """Geodesic distance of points ``[..., 2]`` to the goal, shape ``[...]`` (dtype and device of ``xy``)."""
        flat = xy.reshape(-1, 2).to(torch.float64)
        out = torch.empty(flat.shape[0], dtype=torch.float64, device=flat.device)
        nodes = self.nodes.to(flat.device)
        node_distance = self.node_distance.to(flat.device)
        boxes = self.boxes.to(flat.device)
        for start in range(0, flat.shape[0], self.chunk_size):
            p = flat[start : start + self.chunk_size, None]  # [C, 1, 2]
            blocked = segment_hits_boxes(p, nodes[None], boxes, self._margin)  # [C, M]
            total = torch.linalg.vector_norm(p - nodes[None], dim=-1) + node_distance
            out[start : start + self.chunk_size] = torch.where(blocked, _INF, total).amin(-1)
        return out.reshape(xy.shape[:-1]).to(xy.dtype if xy.is_floating_point() else torch.float32)


def disc_samples(n: int, center: torch.Tensor, radius: float, generator: torch.Generator | None) -> torch.Tensor:
    """``n`` points uniform in a disc (area-uniform: radius ~ sqrt(U))."""
    u = torch.rand(n, 2, generator=generator, dtype=torch.float64)
    r = radius * u[:, 0].sqrt()
    angle = 2 * math.pi * u[:, 1]
    return center + torch.stack([r * angle.cos(), r * angle.sin()], -1)


class DistanceTable:
    """The geodesic distance tabulated on a grid and read back by bilinear interpolation (for the per-step path).

    Grid nodes that fall inside a wall take the distance of their projection onto the nearest free face, so the
    interpolation near a thin wall only mixes values from the query's own side. The geodesic distance is
    1-Lipschitz, so the interpolation error is of the order of the grid step (bounded in the tests).

    Args:
        geodesic (GeodesicDistance): the exact distance.
        resolution (float): grid step. Defaults to ``0.02``.
    """

    def __init__(self, geodesic: GeodesicDistance, *, resolution: float = 0.02) -> None:
        b = geodesic.boundary
        self.boundary = b
        self.cells = int(math.ceil(2 * b / resolution))
        self.step = 2 * b / self.cells
        axis = torch.linspace(-b, b, self.cells + 1, dtype=torch.float64)
        grid = torch.stack(torch.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
        inside = inside_boxes(grid, geodesic.boxes).reshape(self.cells + 1, self.cells + 1)
        values = torch.zeros(inside.shape, dtype=torch.float64)
        values[~inside] = geodesic(grid.reshape(inside.shape + (2,))[~inside])
        if inside.any():
            # Each node inside a wall copies its nearest free node: on a thin wall that is the near side's value.
            _, (ix, iy) = distance_transform_edt(inside.numpy(), return_indices=True)
            values = values[torch.from_numpy(ix), torch.from_numpy(iy)]
        self.table = values.to(torch.float32)

    def __call__(self, xy: torch.Tensor) -> torch.Tensor:
        flat = self.table.to(xy.device).reshape(-1)
        n = self.cells + 1
        u = ((xy.to(torch.float32) + self.boundary) / self.step).clamp(0, self.cells - 1e-4)
        i0 = u.floor()
        fx, fy = (u - i0).unbind(-1)
        i0 = i0.long()
        base = i0[..., 0] * n + i0[..., 1]
        v00, v01 = flat.take(base), flat.take(base + 1)
        v10, v11 = flat.take(base + n), flat.take(base + n + 1)
        return torch.lerp(torch.lerp(v00, v10, fx), torch.lerp(v01, v11, fx), fy)
