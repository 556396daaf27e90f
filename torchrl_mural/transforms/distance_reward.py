"""The DDL reward ``r(s) = -d(s, g)`` of a learned dynamical distance to one goal state, in every placement."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from tensordict.utils import NestedKey

from torchrl_mural.nml.base import check_features
from torchrl_mural.objectives.ddl import DynamicalDistance
from torchrl_mural.transforms.state_reward import StateRewardTransform

__all__ = ["GoalDistanceRewardTransform"]


class GoalDistanceRewardTransform(StateRewardTransform):
    """Write ``scale * -d(s, goal)`` as the reward, with ``d`` a :class:`~torchrl_mural.objectives.DynamicalDistance`.

    The DDL baseline of the MURAL appendix: SAC given the ground-truth goal state ``g`` and the reward
    ``r(s) = -d^pi(s, g)``. Placements (env, collector postproc, replay buffer with relabelling), the
    ``score`` of ``s_t`` or ``s_t+1``, key handling and specs are those of every
    :class:`~torchrl_mural.transforms.StateRewardTransform` (as for the classifier rewards); only the scoring differs.

    Args:
        distance (DynamicalDistance): the distance network.
        goal (Tensor): the goal state ``[d]`` in the distance network's input space.

    Keyword Args:
        in_keys, out_keys, score: as in ``ClassifierRewardTransform``. scale (float): multiplies the reward.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> d = DynamicalDistance(2, hidden_sizes=(16,))
        >>> env = TransformedEnv(PointMazeEnv("zigzag", batch_size=[3]),
        ...                      GoalDistanceRewardTransform(d, torch.tensor([3.0, 3.0])))
        >>> check_env_specs(env)
        >>> env.rollout(4)["next", "reward"].shape
        torch.Size([3, 4, 1])
    """

    def __init__(
        self,
        distance: DynamicalDistance,
        goal: torch.Tensor,
        *,
        in_keys: NestedKey | Sequence[NestedKey] | None = None,
        out_keys: NestedKey | Sequence[NestedKey] | None = None,
        score: Literal["state", "next_state"] = "state",
        scale: float = 1.0,
    ) -> None:
        if not isinstance(distance, DynamicalDistance):
            raise TypeError(f"distance must be a DynamicalDistance, got {type(distance).__name__}.")
        goal = torch.as_tensor(goal, dtype=torch.float32)
        if goal.shape != (distance.in_features,):
            raise ValueError(f"goal must have shape [{distance.in_features}], got {tuple(goal.shape)}.")
        check_features(goal[None], distance.in_features, "goal")
        super().__init__(in_keys=in_keys, out_keys=out_keys, score=score, scale=scale)
        self.distance = distance
        self.register_buffer("goal", goal)

    def reward(self, x: torch.Tensor) -> torch.Tensor:
        """``scale * -d(x, goal)`` as float32 ``[..., 1]`` without gradient."""
        with torch.no_grad():
            r = -self.distance(x, self.goal.to(x.device))
            return (self.scale * r.to(torch.float32)).unsqueeze(-1).detach()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(in_keys={self.in_keys}, out_key={self.out_key!r}, goal={self.goal.tolist()}, "
            f"score={self.score!r}, scale={self.scale})"
        )
