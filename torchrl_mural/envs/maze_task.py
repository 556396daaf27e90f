"""The point mazes behind the goal-task interface of :class:`~torchrl_mural.envs.tasks.GoalTask`, with pictures."""

from __future__ import annotations

import dataclasses
import numbers

from collections.abc import Callable

import torch
from tensordict import TensorDictBase

from torchrl_mural.envs.geometry import disc_samples
from torchrl_mural.envs.layouts import MazeLayout, get_layout
from torchrl_mural.envs.point_maze import PointMazeEnv

__all__ = ["PointMazeTask"]

RewardOfStates = Callable[..., "torch.Tensor | None"]  # (x [..., d], *, distance [...]) -> reward [...] or None


class PointMazeTask:
    """A point maze as a goal task: batched envs, success examples, the goal state, and training pictures.

    The goal-task interface (shared with :class:`~torchrl_mural.envs.tasks.GoalTask`): :meth:`make_env`,
    :meth:`goal_examples`, :meth:`success_states`, :meth:`goal_state`, :meth:`visit_metrics`, ``goal_distance_key``
    (the env output the evaluation reads) and ``example_positions`` (true positions of the last goal examples
    drawn, for pictures: :func:`~torchrl_mural.plotting.task_snapshot` draws a maze task's training picture).

    Args:
        layout (str or MazeLayout): the maze.

    Keyword Args:
        shuffled_grid, shuffle_seed, hidden_rewards, max_episode_steps: passed to every
            :class:`~torchrl_mural.envs.PointMazeEnv` made.
        goal_example_radius (float, optional): draw the success examples in a disc of this radius around the goal
            instead of the layout's (0.05, the authors' generator); e.g. the success distance (0.5) makes the
            examples cover the whole region that counts as success. Only for layouts that draw examples in a
            disc (not the double-sided maze's box). Defaults to ``None`` (the layout's).

    Examples:
        >>> task = PointMazeTask("zigzag")
        >>> env = task.make_env(4, seed=0)
        >>> task.goal_examples(150, generator=torch.Generator().manual_seed(0)).shape, task.example_positions.shape
        (torch.Size([150, 2]), torch.Size([150, 2]))
        >>> task.goal_state().tolist(), task.goal_distance_key
        ([3.0, 3.0], 'maze_distance')
    """

    goal_distance_key = "maze_distance"

    def __init__(
        self,
        layout: str | MazeLayout,
        *,
        shuffled_grid: bool = False,
        shuffle_seed: int = 0,
        hidden_rewards: bool = False,
        max_episode_steps: int = 100,
        goal_example_radius: float | None = None,
    ) -> None:
        self.layout = get_layout(layout)
        if goal_example_radius is not None:
            self.layout = _with_example_radius(self.layout, goal_example_radius)
        self.env_kwargs = dict(
            shuffled_grid=shuffled_grid,
            shuffle_seed=shuffle_seed,
            hidden_rewards=hidden_rewards,
            max_episode_steps=max_episode_steps,
        )
        self.max_episode_steps = int(max_episode_steps)
        self.example_positions: torch.Tensor | None = None
        self._maze = PointMazeEnv(self.layout, **self.env_kwargs, seed=0)  # geometry and observation map only

    @property
    def name(self) -> str:
        return self.layout.name

    def make_env(self, num_envs: int = 1, *, seed: int = 0, device: str | torch.device = "cpu") -> PointMazeEnv:
        """``num_envs`` mazes stepping as one batch ``[num_envs]``."""
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}.")
        return PointMazeEnv(self.layout, batch_size=[num_envs], device=device, seed=seed, **self.env_kwargs)

    def goal_examples(self, n: int = 150, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """``n`` success examples ``[n, 2]`` in observation space; their true positions stay in
        ``example_positions``."""
        self.example_positions = self._maze.goal_example_positions(n, generator=generator)
        return self._maze.observe(self.example_positions)

    def success_states(self, n: int = 128, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """``n`` observations ``[n, 2]`` spread uniformly over the whole success region (free positions within the
        success distance of the goal), for diagnostics: by default the goal examples cover only a small disc of it
        (with ``goal_example_radius`` equal to the success distance these states share the examples' distribution).

        Examples:
            >>> task = PointMazeTask("zigzag")
            >>> xy = task.success_states(50, generator=torch.Generator().manual_seed(0))
            >>> bool((PointMazeEnv("zigzag").maze_distance(xy) < task.layout.success_distance).all())
            True
        """
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}.")
        goal = torch.tensor(self.layout.goal, dtype=torch.float64)
        kept = torch.empty(0, 2)
        while len(kept) < n:
            cand = disc_samples(4 * n, goal, self.layout.success_distance, generator).to(torch.float32)
            ok = ~self._maze.is_in_wall(cand) & (self._maze.maze_distance(cand) < self.layout.success_distance)
            kept = torch.cat([kept, cand[ok]])
        return self._maze.observe(kept[:n])

    def goal_state(self) -> torch.Tensor:
        """The goal's observation ``[2]`` (DDL's ``g``)."""
        return self._maze.observe(torch.tensor(self.layout.goal))

    def visit_metrics(self, states: TensorDictBase) -> dict[str, float]:
        """Shares of the true positions in ``states["position"]`` left and right of the start and inside a hidden
        reward region, on layouts with hidden rewards (the double-sided maze, Fig. 14/18: does the agent explore
        both sides, or only the side of the examples?); ``{}`` on the other layouts. States at the start's x count
        on neither side.

        Examples:
            >>> task = PointMazeTask("double_sided")
            >>> rollout = task.make_env(2, seed=0).rollout(5)
            >>> sorted(task.visit_metrics(rollout["next"]))
            ['hidden_share', 'left_share', 'right_share']
            >>> PointMazeTask("zigzag").visit_metrics(rollout["next"])
            {}
        """
        if not self.layout.hidden_goals:
            return {}
        xy = states["position"].reshape(-1, 2)
        offset = xy[:, 0] - self.layout.start[0]
        hidden = torch.tensor(self.layout.hidden_goals, dtype=xy.dtype, device=xy.device)
        inside = torch.linalg.vector_norm(xy.unsqueeze(-2) - hidden, dim=-1).amin(-1) < self.layout.hidden_goal_radius
        # ratios of integer counts in float64: float32 means of complementary masks can sum to 1 + 3e-8
        count = offset.numel()
        return {
            "left_share": int((offset < 0).sum()) / count,
            "right_share": int((offset > 0).sum()) / count,
            "hidden_share": int(inside.sum()) / count,
        }

    def reward_of_positions(self, reward: RewardOfStates) -> Callable[[torch.Tensor], torch.Tensor]:
        """``xy [..., 2] -> reward [...]`` of true positions, from a reward of observations."""
        maze = self._maze

        def fn(xy: torch.Tensor) -> torch.Tensor:
            raw = maze.maze_distance(xy).reshape(xy.shape[:-1])
            finite = torch.isfinite(raw)  # inside a wall the distance is inf: show the farthest free point's
            distance = torch.where(finite, raw, raw[finite].max() if finite.any() else torch.zeros(()))
            out = reward(maze.observe(xy), distance=distance)
            if out is None:  # no learned reward: the env's sparse success reward
                return (raw < self.layout.success_distance).to(torch.float32)
            return out

        return fn


def _with_example_radius(layout: MazeLayout, radius: float) -> MazeLayout:
    """``layout`` with its success examples drawn in a disc of ``radius`` around the goal."""
    if layout.goal_example_low is not None:
        raise ValueError(
            f"goal_example_radius is set but layout {layout.name!r} draws its examples from a box "
            f"({layout.goal_example_low} to {layout.goal_example_high}), not a disc around the goal."
        )
    if isinstance(radius, bool) or not isinstance(radius, numbers.Real) or not 0 < radius <= layout.success_distance:
        raise ValueError(
            f"goal_example_radius must be a number in (0, {layout.success_distance}] (the layout's success distance: "
            f"examples are kept only inside the success region), got {radius!r}."
        )
    return dataclasses.replace(layout, goal_example_radius=float(radius))
