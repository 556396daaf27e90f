"""Environments: the batched point mazes of the paper (and, later, adapters for the MuJoCo task families)."""

from __future__ import annotations

from torchrl_mural.envs.layouts import LAYOUTS, MazeLayout, available_layouts, get_layout, register_layout
from torchrl_mural.envs.point_maze import PointMazeEnv, ShuffledGrid
from torchrl_mural.envs.maze_task import PointMazeTask

__all__ = [
    "LAYOUTS",
    "MazeLayout",
    "PointMazeEnv",
    "PointMazeTask",
    "ShuffledGrid",
    "available_layouts",
    "get_layout",
    "register_layout",
]
