"""The goal task and its batched envs, from ``cfg.env``."""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf
from torchrl.envs import EnvBase

from torchrl_mural.envs import PointMazeTask


def make_task(cfg: DictConfig):
    """The goal task of ``cfg.env``: a :class:`~torchrl_mural.envs.PointMazeTask` (``kind: point_maze``) or a
    :class:`~torchrl_mural.envs.tasks.GoalTask` (``kind: task``); both build envs, success examples, the goal
    state and (mazes) pictures."""
    env_cfg = cfg.env
    if env_cfg.kind == "point_maze":
        return PointMazeTask(
            env_cfg.layout,
            shuffled_grid=env_cfg.shuffled_grid,
            shuffle_seed=env_cfg.shuffle_seed,
            hidden_rewards=env_cfg.hidden_rewards,
            max_episode_steps=env_cfg.max_episode_steps,
            goal_example_radius=env_cfg.get("goal_example_radius"),
        )
    if env_cfg.kind == "task":
        from torchrl_mural.envs.tasks import get_task

        options = env_cfg.get("task_options")  # the task constructor's keyword arguments, e.g. the ant's gear
        if options is not None and not isinstance(options, DictConfig):
            raise ValueError(
                f"env.task_options must be a mapping of the task's keyword arguments (e.g. {{actuator_gear: 30}}), "
                f"got {options!r}."
            )
        return get_task(env_cfg.task, **(OmegaConf.to_container(options, resolve=True) if options else {}))
    raise ValueError(f"Unknown env.kind {env_cfg.kind!r}; available: ['point_maze', 'task'].")


def make_env(cfg: DictConfig, *, batch_size: int, seed: int, task=None) -> EnvBase:
    """The env of ``cfg.env`` with ``batch_size`` copies stepping as one batch."""
    task = task if task is not None else make_task(cfg)
    return task.make_env(batch_size, seed=seed, device=cfg.device)
