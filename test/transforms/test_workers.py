"""A learned reward and processes: a ParallelEnv worker copy is refused, the batched-env placement follows every fit."""

from __future__ import annotations

import os
import pickle

import pytest
import torch
from torchrl.envs import ParallelEnv, SerialEnv, TransformedEnv

from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.nml import MetaNML, MLEClassifier
from torchrl_mural.transforms import ClassifierRewardTransform, CountBonusTransform, MetaNMLRewardTransform

_CLASSIFIER = MLEClassifier(2, hidden_sizes=(8,))


def _maze_with_reward():
    return TransformedEnv(PointMazeEnv("zigzag"), ClassifierRewardTransform(_CLASSIFIER, out_keys=["learned"]))


def test_parallel_env_with_the_reward_in_its_workers_is_refused_at_construction():
    with pytest.raises(
        RuntimeError,
        match=r"ClassifierRewardTransform cannot score inside a ParallelEnv worker.*"
        r"TransformedEnv\(ParallelEnv\(n, make_env\), transform\)",
    ):
        ParallelEnv(2, _maze_with_reward)


def test_serial_env_workers_share_the_model():
    env = SerialEnv(2, _maze_with_reward)
    td = env.rollout(3)
    expected = _CLASSIFIER.p_success(td["observation"])
    torch.testing.assert_close(td["next", "learned"][..., 0], expected)


@pytest.mark.parametrize(
    "make",
    [
        lambda: ClassifierRewardTransform(MLEClassifier(2, hidden_sizes=(4,))),
        lambda: CountBonusTransform(torch.zeros(2), torch.ones(2), bins=4),
    ],
)
def test_a_copy_in_another_process_refuses_to_score(make):
    """What a multiprocess collector's env holds: the transform unpickled in a process that is not its own."""
    copy = pickle.loads(pickle.dumps(make()))
    copy._home_pid = os.getpid() + 1  # as if built in the parent process
    td = PointMazeEnv("zigzag", batch_size=[2]).rollout(2)
    with pytest.raises(RuntimeError, match=r"cannot score inside process .* \(it was built in"):
        copy(td)


def test_reward_on_a_parallel_env_follows_every_fit():
    """The supported batched placement: the transform on the ParallelEnv (main process) scores with the classifier
    the main process last fit, after each of three fits (the default MetaNML, exact to 1e-6)."""
    torch.manual_seed(0)
    maze = PointMazeEnv("zigzag", batch_size=[64])
    model = MetaNML(2, hidden_sizes=(32, 32), num_pool_positives=64, num_pool_negatives=64, num_query_points=8)
    transform = MetaNMLRewardTransform(model, out_keys=["learned"])
    env = TransformedEnv(ParallelEnv(2, lambda: PointMazeEnv("zigzag")), transform)
    try:
        for fit in range(3):
            visited = maze.rollout(5)["observation"].reshape(-1, 2)
            model.fit(maze.goal_examples(32), visited, num_steps=2)
            td = env.rollout(4)
            torch.testing.assert_close(
                td["next", "learned"][..., 0],
                model.p_success(td["observation"]),
                atol=1e-6,
                rtol=0,
                msg=f"after fit {fit}",
            )
    finally:
        env.close()
