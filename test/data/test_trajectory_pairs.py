"""Same-trajectory pairs for DDL, and the distance network learning time gaps from them."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_mural.data import sample_trajectory_pairs
from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.objectives import DynamicalDistance, DynamicalDistanceLoss
from torchrl_mural.training import DistanceTrainer


def _storage(num_envs=3, frames=300, max_steps=20):
    env = PointMazeEnv("open", batch_size=[num_envs], seed=0, max_episode_steps=max_steps)
    collector = Collector(env, None, frames_per_batch=frames, total_frames=frames)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    return batch.reshape(-1)


def test_pairs_stay_in_one_trajectory_and_gap_is_the_step_difference():
    data = _storage()
    data["row"] = torch.arange(data.shape[0], dtype=torch.float32).unsqueeze(-1)  # read back where a pair came from
    pairs = sample_trajectory_pairs(data, 512, max_gap=20, in_keys=["row"], generator=torch.Generator().manual_seed(0))
    i, j = pairs["observation"][:, 0].long(), pairs["other_observation"][:, 0].long()
    traj, step = data["collector", "traj_ids"], data["step_count"].squeeze(-1)
    assert torch.equal(traj[i], traj[j])
    torch.testing.assert_close((step[j] - step[i]).float(), pairs["distance"])
    assert pairs["distance"].min() == 0 and pairs["distance"].max() == 19
    # i uniform, j uniform among the later states of 20-step episodes: E[gap] = mean_t (19 - t) / 2 = 4.75.
    assert pairs["distance"].float().mean() == pytest.approx(4.75, abs=0.6)
    assert (pairs["distance"] == 0).float().mean() > 0.1  # a state is paired with itself at gap 0


def test_pairs_errors():
    data = _storage()
    with pytest.raises(KeyError, match="traj_ids"):
        sample_trajectory_pairs(data.exclude("collector"), 4, max_gap=5)
    with pytest.raises(ValueError, match="empty"):
        sample_trajectory_pairs(data[:0], 4, max_gap=5)
    with pytest.raises(ValueError, match="max_gap"):
        sample_trajectory_pairs(data, 4, max_gap=0)


def test_distance_network_learns_step_gaps_on_an_open_arena():
    torch.manual_seed(0)
    data = _storage(num_envs=8, frames=8 * 200)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10_000))
    rb.extend(data)
    net = DynamicalDistance(2, hidden_sizes=(64, 64))
    trainer = DistanceTrainer(
        DynamicalDistanceLoss(net), rb, frames_per_epoch=1000, train_every=10, steps_per_train=3, max_gap=20, lr=3e-3
    )
    trainer.step(epoch=0)
    assert trainer.steps_taken == 300
    last = trainer.step(epoch=1)
    # Better than the best constant guess (the gaps' median) of these random-walk pairs.
    gaps = sample_trajectory_pairs(data, 4096, max_gap=20)["distance"]
    constant_error = (gaps - gaps.median()).abs().mean()
    assert last["ddl/distance_error"] < 0.8 * constant_error
    # A state is 0 steps from itself and more steps from farther states: the learned distance orders them.
    s = torch.zeros(1, 2)
    with torch.no_grad():
        near, far = net(s, torch.tensor([[0.3, 0.0]])), net(s, torch.tensor([[2.5, 0.0]]))
    assert far > near


def test_distance_trainer_schedule_carries_fractions():
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    rb.extend(_storage(frames=60))
    trainer = DistanceTrainer(
        DynamicalDistanceLoss(DynamicalDistance(2, (8,))),
        rb,
        frames_per_epoch=100,
        train_every=64,
        steps_per_train=1,
        max_gap=20,
        batch_size=8,
    )
    done = [trainer.step(e) is not None for e in range(4)]  # 100/64 = 1.5625 steps per epoch
    assert trainer.steps_taken == 6 and done == [True, True, True, True]
    with pytest.raises(ValueError, match="train_every"):
        DistanceTrainer(DynamicalDistanceLoss(DynamicalDistance(2, (8,))), rb, frames_per_epoch=10, train_every=0)


def test_distance_loss_keys_are_configurable():
    loss = DynamicalDistanceLoss(DynamicalDistance(2, (8,)))
    loss.set_keys(observation="a", other_observation="b", distance="gap")
    td = TensorDict({"a": torch.zeros(4, 2), "b": torch.ones(4, 2), "gap": torch.ones(4)}, [4])
    assert loss(td)["loss_distance"].ndim == 0
