"""Deterministic evaluation episodes scored by the ground truth (success flag and distance to the goal)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["evaluate_policy"]


def evaluate_policy(
    policy: TensorDictModuleBase,
    env: EnvBase,
    *,
    max_steps: int,
    success_key: NestedKey = "success",
    distance_key: NestedKey | None = "maze_distance",
) -> tuple[dict[str, float], TensorDictBase]:
    """Run one batch of deterministic episodes on ``env`` and score their final states.

    Success is read at the last step of each episode (the paper thresholds the final-state distance), from the
    env's ground-truth ``("next", success_key)``; the distance key, when given, is averaged at the last step and its
    minimum over the episode is reported too.

    Returns:
        ``(metrics, rollout)`` where metrics has ``eval/success_rate``, ``eval/final_distance``,
        ``eval/min_distance`` and ``eval/env_return``, and rollout is the ``[*batch, T]`` tensordict.

    Examples:
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> from tensordict.nn import TensorDictModule
        >>> policy = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 2), ["observation"], ["action"])
        >>> metrics, _ = evaluate_policy(policy, PointMazeEnv("open", batch_size=[2]), max_steps=10)
        >>> metrics["eval/success_rate"]
        0.0
    """
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        rollout = env.rollout(max_steps, policy, break_when_any_done=False, auto_cast_to_device=True)
    nxt = rollout["next"]
    metrics = {
        "eval/success_rate": float(nxt[success_key][..., -1, :].float().mean()),
        "eval/env_return": float(nxt["reward"].sum(-2).mean()),
    }
    if distance_key is not None:
        metrics["eval/final_distance"] = float(nxt[distance_key][..., -1, :].mean())
        metrics["eval/min_distance"] = float(nxt[distance_key].amin(-2).mean())
    return metrics, rollout
