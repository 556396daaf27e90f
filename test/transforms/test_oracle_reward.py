"""The privileged oracle reward: -scale * the env's ground-truth goal distance of s_t+1, in every placement."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.transforms import OracleDistanceRewardTransform


def test_env_placement_pays_minus_scaled_maze_distance_of_the_next_state():
    env = TransformedEnv(PointMazeEnv("zigzag", batch_size=[3], seed=0), OracleDistanceRewardTransform(scale=0.5))
    check_env_specs(env)
    td = env.rollout(6)
    torch.testing.assert_close(td["next", "reward"], -0.5 * td["next", "maze_distance"])
    assert (td["next", "reward"] < 0).all()  # never at the goal in 6 steps from the start


def test_collector_and_replay_buffer_placements_agree_with_the_env():
    base = PointMazeEnv("spiral", batch_size=[2], seed=1)
    rollout = base.rollout(5, break_when_any_done=False)
    labelled = OracleDistanceRewardTransform()(rollout.clone())  # collector postproc
    torch.testing.assert_close(labelled["next", "reward"], -0.25 * rollout["next", "maze_distance"])
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), batch_size=4)
    rb.append_transform(OracleDistanceRewardTransform())
    rb.extend(rollout.reshape(-1))
    sample = rb.sample()
    torch.testing.assert_close(sample["next", "reward"], -0.25 * sample["next", "maze_distance"])


def test_reward_keeps_the_dtype_of_a_float64_reward():
    td = TensorDict(
        {
            "next": {
                "reward": torch.zeros(4, 1, dtype=torch.float64),
                "goal_distance": torch.ones(4, 1, dtype=torch.float32),
            }
        },
        [4],
    )
    out = OracleDistanceRewardTransform(distance_key="goal_distance")(td)
    assert out["next", "reward"].dtype == torch.float64 and (out["next", "reward"] == -0.25).all()


def test_missing_distance_and_bad_scale_are_clear_errors():
    td = TensorDict({"next": {"reward": torch.zeros(2, 1)}}, [2])
    with pytest.raises(KeyError, match="no 'goal_distance' entry.*set distance_key"):
        OracleDistanceRewardTransform(distance_key="goal_distance")(td)
    with pytest.raises(KeyError, match="expects transitions with a 'next' entry"):
        OracleDistanceRewardTransform()(TensorDict({"reward": torch.zeros(2, 1)}, [2]))
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ValueError, match="scale must be a finite positive number"):
            OracleDistanceRewardTransform(scale=bad)
