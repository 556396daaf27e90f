"""A privileged dense reward ``-scale * distance(s_t+1, goal)`` read from the env's ground truth: for diagnosis only.

``baseline=oracle`` trains SAC on it through the same script, learner and evaluation as every learned-reward
method. It answers one question before any learned reward is worth its CPU: can this learner reach the goal when
the reward is perfect? It uses information (the maze distance) that outcome-driven RL does not have.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite
from torchrl.envs import Transform

from torchrl_mural.transforms.state_reward import next_entry

__all__ = ["OracleDistanceRewardTransform"]


class OracleDistanceRewardTransform(Transform):
    """Overwrite ``("next", "reward")`` with ``-scale * ("next", distance_key)`` (privileged, diagnosis only).

    The distance is the env's own ground-truth goal distance of the next state (``maze_distance`` on the point
    mazes, ``goal_distance`` on the MuJoCo tasks), so the reward is never stale and needs no model: it works on an
    env, as a collector postproc and on replay-buffer samples alike. The reward is ``<= 0`` everywhere: with
    positive dense rewards SAC was measured to be pessimistic on the zigzag maze
    (docs/experiments/zigzag-history.md, "Third round").
    The reward keeps the dtype of the env's reward spec.

    Keyword Args:
        distance_key (NestedKey): the distance entry of the next state. Defaults to ``"maze_distance"``.
        scale (float): positive factor. Defaults to ``0.25`` (one unit of reward per 4 maze units).

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> env = TransformedEnv(PointMazeEnv("zigzag", batch_size=[2]), OracleDistanceRewardTransform())
        >>> check_env_specs(env)
        >>> td = env.rollout(3)
        >>> torch.allclose(td["next", "reward"], -0.25 * td["next", "maze_distance"])
        True
    """

    def __init__(self, *, distance_key: NestedKey = "maze_distance", scale: float = 0.25) -> None:
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a finite positive number, got {scale!r}.")
        super().__init__(in_keys=[distance_key], out_keys=["reward"])
        self.scale = float(scale)

    def reward_from_distance(self, distance: torch.Tensor) -> torch.Tensor:
        """The reward ``-scale * distance`` of goal distances (float32, the shape of ``distance``), for maps."""
        return -self.scale * torch.as_tensor(distance, dtype=torch.float32)

    def _reward(self, next_tensordict: TensorDictBase, like: torch.Tensor | None) -> torch.Tensor:
        key = self.in_keys[0]
        distance = next_tensordict.get(key, None)
        if distance is None:
            raise KeyError(
                f"{type(self).__name__}: the next state has no {key!r} entry (keys "
                f"{sorted(map(str, next_tensordict.keys(True, True)))}); set distance_key to the env's goal distance."
            )
        if not torch.isfinite(distance).all():  # e.g. a state inside a wall: never a silent infinite reward
            raise ValueError(f"{type(self).__name__}: {key!r} holds non-finite distances (nan or inf).")
        dtype = like.dtype if like is not None else torch.float32
        return (-self.scale * distance).to(dtype)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set("reward", self._reward(next_tensordict, next_tensordict.get("reward", None)))
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Label whole transitions (collector batches, replay-buffer samples) from their ``"next"`` entry."""
        next_tensordict = next_entry(self, tensordict)
        next_tensordict.set("reward", self._reward(next_tensordict, next_tensordict.get("reward", None)))
        return tensordict

    def relabel(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Rewrite the reward of stored transitions (what :meth:`forward` does: the distance never goes stale)."""
        return self.forward(tensordict)

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        return reward_spec  # same key, shape and dtype: only the values change

    def __repr__(self) -> str:
        return f"{type(self).__name__}(distance_key={self.in_keys[0]!r}, scale={self.scale})"
