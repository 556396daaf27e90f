"""Pictures of point mazes: walls, start, goal, goal examples, trajectories and heat maps (PNG via matplotlib)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display needed, in tests and on servers
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDictBase  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from torchrl_mural.envs.layouts import MazeLayout, get_layout  # noqa: E402
from torchrl_mural.envs.maze_task import PointMazeTask  # noqa: E402

__all__ = ["draw_maze", "state_grid", "save_figure", "task_snapshot", "visitation_histogram", "training_snapshot"]


def state_grid(layout: MazeLayout | str, resolution: int = 100) -> torch.Tensor:
    """Cell centres of a ``resolution x resolution`` grid over the arena, shape ``[resolution, resolution, 2]``.

    Row ``i`` is the y index and column ``j`` the x index, the layout ``imshow`` expects.
    """
    b = get_layout(layout).boundary
    axis = torch.linspace(-b, b, resolution + 1)
    centres = (axis[:-1] + axis[1:]) / 2
    yy, xx = torch.meshgrid(centres, centres, indexing="ij")
    return torch.stack([xx, yy], -1)


def draw_maze(
    layout: MazeLayout | str,
    *,
    ax: plt.Axes | None = None,
    goal_examples: torch.Tensor | None = None,
    trajectories: torch.Tensor | None = None,
    heatmap: torch.Tensor | Callable[[torch.Tensor], torch.Tensor] | None = None,
    heatmap_resolution: int = 100,
    heatmap_label: str | None = None,
    heatmap_range: tuple[float, float] | None = None,
    cmap: str = "viridis",
    title: str | None = None,
) -> plt.Axes:
    """Draw a maze layout and, optionally, goal examples, trajectories and a heat map over the state space.

    Args:
        layout (MazeLayout or str): the layout (or its registered name).

    Keyword Args:
        ax (matplotlib Axes, optional): where to draw; a new figure when omitted.
        goal_examples (Tensor, optional): true positions ``[n, 2]`` of success examples.
        trajectories (Tensor, optional): true positions ``[..., T, 2]``; each leading index is one line.
        heatmap (Tensor or callable, optional): values ``[R, R]`` on :func:`state_grid` (row = y), or a function
            mapping positions ``[..., 2]`` to values ``[...]`` (e.g. a learned reward), evaluated on that grid.
        heatmap_resolution (int): grid size when ``heatmap`` is a function. Defaults to ``100``.
        heatmap_label (str, optional): colour-bar label.
        heatmap_range (tuple of float, optional): fixed colour limits ``(vmin, vmax)`` (maps compared side by side);
            the data's range by default.
        cmap (str): matplotlib colour map of the heat map. Defaults to ``"viridis"``.
        title (str, optional): axes title.

    Returns:
        The matplotlib Axes.

    Examples:
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> env = PointMazeEnv("zigzag")
        >>> ax = draw_maze("zigzag", heatmap=env.maze_distance, heatmap_label="maze distance")
        >>> save_figure(ax, "/tmp/zigzag.png")  # doctest: +SKIP
    """
    layout = get_layout(layout)
    b = layout.boundary
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    if heatmap is not None:
        if callable(heatmap):
            with torch.no_grad():
                heatmap = heatmap(state_grid(layout, heatmap_resolution))
        values = torch.as_tensor(heatmap).detach().float().cpu()
        if values.ndim != 2:
            raise ValueError(f"heatmap must have shape [R, R], got {tuple(values.shape)}.")
        vmin, vmax = heatmap_range if heatmap_range is not None else (None, None)
        image = ax.imshow(
            values.numpy(),
            origin="lower",
            extent=(-b, b, -b, b),
            cmap=cmap,
            vmin=vmin,
            vmax=vmax,
            interpolation="nearest",
        )
        ax.figure.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label=heatmap_label)
    for x0, y0, x1, y1 in layout.wall_boxes().tolist():
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.25", zorder=3))
    for centre in layout.hidden_goals:
        ax.add_patch(Circle(centre, layout.hidden_goal_radius, fill=False, ec="orange", lw=1.5, zorder=4))
    if trajectories is not None:
        paths = torch.as_tensor(trajectories).detach().float().cpu()
        paths = paths.reshape(-1, paths.shape[-2], 2)
        for path in paths:
            ax.plot(path[:, 0], path[:, 1], lw=1.0, alpha=0.8, zorder=5)
            ax.plot(path[-1, 0], path[-1, 1], "o", ms=3, color="black", zorder=6)
    if goal_examples is not None:
        g = torch.as_tensor(goal_examples).detach().float().cpu()
        ax.scatter(g[:, 0], g[:, 1], s=4, c="red", zorder=6, label="goal examples")
    ax.plot(*layout.start, marker="s", ms=8, color="tab:blue", zorder=7, label="start")
    ax.plot(*layout.goal, marker="*", ms=12, color="gold", mec="black", zorder=7, label="goal")
    ax.set_xlim(-b, b)
    ax.set_ylim(-b, b)
    ax.set_aspect("equal")
    ax.set_title(title or layout.name)
    ax.legend(loc="lower right", fontsize=7)
    return ax


def save_figure(ax: plt.Axes, path: str | Path, *, dpi: int = 110) -> Path:
    """Save the figure of ``ax`` as PNG (creating folders) and close it; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = ax.figure
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def visitation_histogram(positions: torch.Tensor, layout: MazeLayout | str, resolution: int = 50) -> torch.Tensor:
    """Counts of true positions ``[..., 2]`` on a ``resolution x resolution`` grid (row = y), for :func:`draw_maze`."""
    b = get_layout(layout).boundary
    xy = torch.as_tensor(positions).detach().float().cpu().reshape(-1, 2)
    idx = ((xy + b) / (2 * b) * resolution).floor().long().clamp(0, resolution - 1)
    flat = idx[:, 1] * resolution + idx[:, 0]
    return torch.bincount(flat, minlength=resolution**2).reshape(resolution, resolution).float()


def training_snapshot(
    layout: MazeLayout | str,
    path: str | Path,
    *,
    reward_fn: Callable[[torch.Tensor], torch.Tensor] | None,
    visited_positions: torch.Tensor | None,
    eval_positions: torch.Tensor | None,
    goal_positions: torch.Tensor | None = None,
    resolution: int = 50,
    title: str = "",
) -> Path:
    """One PNG with three panels: the learned reward over the state space, state visitation, eval trajectories.

    ``reward_fn`` maps *true* positions ``[..., 2]`` to rewards ``[...]`` (compose it with the env's observation
    map in shuffled mode).
    """
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    if reward_fn is not None:
        draw_maze(
            layout,
            ax=axes[0],
            heatmap=reward_fn,
            heatmap_resolution=resolution,
            heatmap_label="reward",
            goal_examples=goal_positions,
            title=f"learned reward {title}",
        )
    else:
        draw_maze(layout, ax=axes[0], title="no learned reward")
    if visited_positions is not None and len(visited_positions):
        counts = visitation_histogram(visited_positions, layout, resolution)
        draw_maze(
            layout,
            ax=axes[1],
            heatmap=torch.log1p(counts),
            heatmap_label="log(1 + visits)",
            title=f"visitation {title}",
        )
    else:
        draw_maze(layout, ax=axes[1], title="visitation")
    draw_maze(layout, ax=axes[2], trajectories=eval_positions, title=f"eval trajectories {title}")
    return save_figure(axes[0], path)


def task_snapshot(
    task,
    path: str | Path,
    *,
    reward: Callable[..., torch.Tensor | None],
    stored: TensorDictBase,
    rollout: TensorDictBase,
    resolution: int = 50,
    title: str = "",
) -> Path | None:
    """A goal task's training picture (:func:`training_snapshot`): the learned reward over the maze, the visitation
    of ``stored`` transitions and the eval ``rollout``'s trajectories; ``None`` for tasks whose states are not 2-D
    maze positions (the simulator tasks).

    ``reward(x, distance=d)`` is the reward of observations (``None``: the env's own sparse success reward is
    drawn), e.g. :meth:`~torchrl_mural.training.RewardPipeline.reward`.
    """
    if not isinstance(task, PointMazeTask):
        return None
    trajectories = torch.cat([rollout["position"][..., :1, :], rollout["next", "position"]], dim=-2)
    return training_snapshot(
        task.layout,
        path,
        reward_fn=task.reward_of_positions(reward),
        visited_positions=stored["position"],
        eval_positions=trajectories,
        goal_positions=task.example_positions,
        resolution=resolution,
        title=title,
    )
