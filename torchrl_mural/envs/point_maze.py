"""A batched, pure-torch 2-D point maze: the navigation tasks of MURAL (appendix A.4-A.5)."""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_mural.envs.geometry import (
    DistanceTable,
    GeodesicDistance,
    disc_samples,
    inside_boxes,
    move_with_walls,
)
from torchrl_mural.data.grid import GridDiscretizer
from torchrl_mural.envs.layouts import MazeLayout, get_layout

__all__ = ["PointMazeEnv", "ShuffledGrid"]


@lru_cache(maxsize=32)
def _distance_tools(layout: MazeLayout) -> tuple[GeodesicDistance, DistanceTable]:
    # Shared by every env on the same layout: the table costs up to ~1.5 s to build.
    geodesic = GeodesicDistance(layout.wall_boxes(torch.float64), layout.goal, layout.boundary)
    return geodesic, DistanceTable(geodesic)


class ShuffledGrid:
    """The discretized, shuffled observation of appendix A.5.1: a 16x16 grid whose 256 cells are permuted.

    One permutation of all cells, drawn from ``seed``: every env built with the same seed (training env, evaluation
    env, goal-example generation) shares it. The authors drew an independent per-axis permutation per env instance,
    so their goal examples lived in other coordinates than the training env; we do not repeat that.

    A cell with (row-major) id ``c`` is observed as the centre-free coordinates of cell ``perm[c]``:
    ``((perm[c] // bins - bins/2) * w, (perm[c] % bins - bins/2) * w)`` with ``w = 2 * boundary / bins``, i.e. the
    authors' value set {-4, -3.5, ..., 3.5} for 16 bins over [-4, 4].

    Examples:
        >>> grid = ShuffledGrid(boundary=4.0, bins=16, seed=0)
        >>> grid(torch.tensor([[-3.0, -3.0]])).shape
        torch.Size([1, 2])
    """

    def __init__(self, *, boundary: float = 4.0, bins: int = 16, seed: int = 0) -> None:
        if bins < 1:
            raise ValueError(f"bins must be >= 1, got {bins}.")
        self.boundary, self.bins = float(boundary), int(bins)
        self.width = 2 * self.boundary / self.bins
        b = self.boundary
        self.discretizer = GridDiscretizer([-b, -b], [b, b], self.bins)
        gen = torch.Generator().manual_seed(int(seed))
        self.permutation = torch.randperm(self.bins**2, generator=gen)

    def cell(self, xy: torch.Tensor) -> torch.Tensor:
        """Row-major cell id of true positions ``[..., 2]``."""
        return self.discretizer.to(xy.device)(xy)

    def __call__(self, xy: torch.Tensor) -> torch.Tensor:
        shuffled = self.permutation.to(xy.device)[self.cell(xy)]
        coords = torch.stack([shuffled // self.bins, shuffled % self.bins], -1)
        return ((coords - self.bins // 2) * self.width).to(torch.float32)


class PointMazeEnv(EnvBase):
    """Point mass in a 2-D maze, batched over any ``batch_size`` as tensor operations (CPU or GPU).

    The agent moves by ``0.5 * clip(action, -1, 1)`` per step in ``[-4, 4]^2``; walls are boxes (centre segments
    inflated by the ball radius 0.15) that the point never enters or crosses. Episodes last 100 steps and end by
    truncation, never termination. Layouts are data (:class:`~torchrl_mural.envs.layouts.MazeLayout`).

    Keys: ``"observation"`` (float32 ``[..., 2]``: the true position, or its shuffled grid cell when
    ``shuffled_grid=True``), ``"position"`` (true position, for evaluation and pictures), ``"maze_distance"`` (the
    geodesic distance to the goal), ``"success"`` (maze distance < 0.5), ``"step_count"``, and the env's
    ``"reward"``: the ground-truth sparse success reward (1 on success, else 0), plus 1 inside a hidden
    reward region when ``hidden_rewards=True``. The ground truth is for evaluation and the sparse-reward baseline;
    learned rewards are written by transforms.

    ``maze_distance`` is read from a fine table (error <= 0.02) and computed exactly below
    ``success_distance + 0.1``, so the success flag is exact; :meth:`maze_distance` is exact everywhere.

    Args:
        layout (str or MazeLayout): ``"zigzag"``, ``"spiral"``, ``"double_sided"``, ``"open"``, another
            registered name, or a layout object. Defaults to ``"zigzag"``.

    Keyword Args:
        batch_size (sequence of int): the env batch shape. Defaults to ``()``.
        device: where the state lives. Defaults to CPU.
        shuffled_grid (bool): observe the shuffled 16x16 grid cell instead of the position. Defaults to ``False``.
        hidden_rewards (bool): add the layout's hidden sparse rewards to the env reward. Defaults to ``False``.
        shuffle_seed (int): seed of the grid permutation, shared by all envs made with it. Defaults to ``0``.
        grid_bins (int): grid size per axis in shuffled mode. Defaults to ``16``.
        max_episode_steps (int): truncation horizon. Defaults to ``100``.
        action_scale (float): displacement per unit action. Defaults to ``0.5``.
        start_noise (float): half-width of a uniform box around the start (0: the paper's fixed start).
            Defaults to ``0.0``.
        seed (int, optional): seeds the env's generator.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = PointMazeEnv("zigzag", batch_size=[8])
        >>> check_env_specs(env)
        >>> td = env.rollout(100)
        >>> td["next", "maze_distance"].shape
        torch.Size([8, 100, 1])
        >>> env.goal_examples(150).shape
        torch.Size([150, 2])
    """

    def __init__(
        self,
        layout: str | MazeLayout = "zigzag",
        *,
        batch_size: Sequence[int] | torch.Size = (),
        device: torch.device | str | None = None,
        shuffled_grid: bool = False,
        hidden_rewards: bool = False,
        shuffle_seed: int = 0,
        grid_bins: int = 16,
        max_episode_steps: int = 100,
        action_scale: float = 0.5,
        start_noise: float = 0.0,
        seed: int | None = None,
    ) -> None:
        self.layout = get_layout(layout)
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}.")
        if action_scale <= 0:
            raise ValueError(f"action_scale must be > 0, got {action_scale}.")
        if start_noise < 0:
            raise ValueError(f"start_noise must be >= 0, got {start_noise}.")
        if hidden_rewards and not self.layout.hidden_goals:
            raise ValueError(f"hidden_rewards=True but layout {self.layout.name!r} has no hidden goals.")
        super().__init__(device=device, batch_size=torch.Size(batch_size))
        self.shuffled_grid = shuffled_grid
        self.hidden_rewards = hidden_rewards
        self.max_episode_steps = int(max_episode_steps)
        self.action_scale = float(action_scale)
        self.start_noise = float(start_noise)
        self.grid = (
            ShuffledGrid(boundary=self.layout.boundary, bins=grid_bins, seed=shuffle_seed) if shuffled_grid else None
        )
        self._geodesic, self._table = _distance_tools(self.layout)
        dev = self.device
        self._boxes = self.layout.wall_boxes(torch.float32, dev)
        self._start = torch.tensor(self.layout.start, dtype=torch.float32, device=dev)
        self._goal = torch.tensor(self.layout.goal, dtype=torch.float32, device=dev)
        self._hidden = torch.tensor(self.layout.hidden_goals, dtype=torch.float32, device=dev).reshape(-1, 2)
        self._position = self._start.expand(*self.batch_size, 2).clone()
        self._step_count = torch.zeros(*self.batch_size, 1, dtype=torch.int64, device=dev)
        self._make_specs()
        self.set_seed(seed if seed is not None else int(torch.empty((), dtype=torch.int64).random_()))

    # ----------------------------------------------------------------------------------------------------- specs
    def _make_specs(self) -> None:
        bs, dev, b = self.batch_size, self.device, self.layout.boundary
        self.action_spec = Bounded(-1.0, 1.0, shape=(*bs, 2), dtype=torch.float32, device=dev)
        self.observation_spec = Composite(
            observation=Bounded(-b, b, shape=(*bs, 2), dtype=torch.float32, device=dev),
            position=Bounded(-b, b, shape=(*bs, 2), dtype=torch.float32, device=dev),
            maze_distance=Unbounded(shape=(*bs, 1), dtype=torch.float32, device=dev),
            success=Binary(n=1, shape=(*bs, 1), dtype=torch.bool, device=dev),
            step_count=Bounded(0, self.max_episode_steps, shape=(*bs, 1), dtype=torch.int64, device=dev),
            shape=bs,
            device=dev,
        )
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=torch.float32, device=dev)
        self.full_done_spec = Composite(
            done=Binary(n=1, shape=(*bs, 1), dtype=torch.bool, device=dev),
            terminated=Binary(n=1, shape=(*bs, 1), dtype=torch.bool, device=dev),
            truncated=Binary(n=1, shape=(*bs, 1), dtype=torch.bool, device=dev),
            shape=bs,
            device=dev,
        )

    # ------------------------------------------------------------------------------------------- ground truth
    def maze_distance(self, xy: torch.Tensor) -> torch.Tensor:
        """Exact geodesic distance to the goal around the inflated walls, for true positions ``[..., 2]``."""
        return self._geodesic(torch.as_tensor(xy, dtype=torch.float32))

    def _fast_maze_distance(self, xy: torch.Tensor) -> torch.Tensor:
        dist = self._table(xy)
        near = dist < self.layout.success_distance + 0.1
        if bool(near.any()):
            dist = dist.masked_scatter(near, self._geodesic(xy[near]).to(dist.dtype))
        return dist

    def observe(self, xy: torch.Tensor) -> torch.Tensor:
        """Map true positions ``[..., 2]`` to the agent's observation (identity, or the shuffled grid)."""
        xy = torch.as_tensor(xy, dtype=torch.float32)
        return self.grid(xy) if self.grid is not None else xy.clone()

    def is_in_wall(self, xy: torch.Tensor) -> torch.Tensor:
        """Whether true positions ``[..., 2]`` lie strictly inside an inflated wall."""
        return inside_boxes(torch.as_tensor(xy), self._boxes.to(torch.as_tensor(xy).device))

    def _observation(self, reward_too: bool) -> TensorDict:
        pos = self._position
        dist = self._fast_maze_distance(pos).unsqueeze(-1)
        success = dist < self.layout.success_distance
        out = {
            "observation": self.observe(pos),
            "position": pos.clone(),
            "maze_distance": dist,
            "success": success,
            "step_count": self._step_count.clone(),
        }
        if reward_too:
            reward = success.to(torch.float32)
            if self.hidden_rewards:
                gap = torch.linalg.vector_norm(pos.unsqueeze(-2) - self._hidden, dim=-1).amin(-1, keepdim=True)
                reward = reward + (gap < self.layout.hidden_goal_radius).to(torch.float32)
            out["reward"] = reward
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    # ------------------------------------------------------------------------------------------------- dynamics
    def _start_positions(self) -> torch.Tensor:
        start = self._start.expand(*self.batch_size, 2)
        if self.start_noise == 0:
            return start.clone()
        noise = torch.rand(start.shape, generator=self._rng, device=self.device) * 2 - 1
        candidate = (start + self.start_noise * noise).clamp(-self.layout.boundary, self.layout.boundary)
        # A noisy start inside a wall falls back to the start itself.
        return torch.where(inside_boxes(candidate, self._boxes).unsqueeze(-1), start, candidate)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        fresh = self._start_positions()
        if mask is None:
            self._position = fresh
            self._step_count = torch.zeros_like(self._step_count)
        else:
            mask = mask.reshape(*self.batch_size, 1)
            self._position = torch.where(mask, fresh, self._position)
            self._step_count = torch.where(mask, torch.zeros_like(self._step_count), self._step_count)
        out = self._observation(reward_too=False)
        falses = torch.zeros(*self.batch_size, 1, dtype=torch.bool, device=self.device)
        out.update({"done": falses, "terminated": falses.clone(), "truncated": falses.clone()})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if action.shape != (*self.batch_size, 2):
            raise ValueError(
                f"action must have shape {(*self.batch_size, 2)} (batch_size + [2]), got {tuple(action.shape)}."
            )
        action = action.to(self.device, torch.float32)
        if not torch.isfinite(action).all():
            raise ValueError("action contains non-finite values (nan or inf).")
        delta = self.action_scale * action.clamp(-1.0, 1.0)
        self._position = move_with_walls(self._position, delta, self._boxes, self.layout.boundary)
        self._step_count = self._step_count + 1
        out = self._observation(reward_too=True)
        truncated = self._step_count >= self.max_episode_steps
        out.update({"done": truncated, "terminated": torch.zeros_like(truncated), "truncated": truncated.clone()})
        return out

    def _set_seed(self, seed: int | None) -> None:
        self._rng = torch.Generator(device=self.device)
        self._rng.manual_seed(int(seed) if seed is not None else 0)

    # -------------------------------------------------------------------------------------------- goal examples
    def goal_example_positions(self, n: int = 150, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """``n`` true positions of success examples: near the goal (within 0.05, like the authors) in free space."""
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}.")
        lay = self.layout
        boxes = self._boxes.to("cpu", torch.float64)
        goal = torch.tensor(lay.goal, dtype=torch.float64)
        kept = torch.empty(0, 2, dtype=torch.float64)
        while kept.shape[0] < n:
            if lay.goal_example_low is not None:
                low = torch.tensor(lay.goal_example_low, dtype=torch.float64)
                high = torch.tensor(lay.goal_example_high, dtype=torch.float64)
                cand = low + (high - low) * torch.rand(2 * n, 2, generator=generator, dtype=torch.float64)
            else:
                cand = disc_samples(2 * n, goal, lay.goal_example_radius, generator)
            cand = cand.clamp(-lay.boundary, lay.boundary)
            ok = ~inside_boxes(cand, boxes)
            ok &= self._geodesic(cand) < lay.success_distance
            kept = torch.cat([kept, cand[ok]])
        return kept[:n].to(torch.float32).to(self.device)

    def goal_examples(self, n: int = 150, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """``n`` success examples ``[n, 2]`` in observation space (shuffled cells in shuffled mode).

        Examples:
            >>> env = PointMazeEnv("spiral")
            >>> bool(env.maze_distance(env.goal_example_positions(10)).lt(0.5).all())
            True
        """
        return self.observe(self.goal_example_positions(n, generator=generator))
