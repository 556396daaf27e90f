"""CountBonusTransform / RNDBonusTransform / GoalDistanceRewardTransform in the three placements."""

from __future__ import annotations

import math

import pytest
import torch
from _reward_helpers import SACLearner
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers import SamplerWithoutReplacement
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.nml import MLEClassifier
from torchrl_mural.objectives import DynamicalDistance
from torchrl_mural.transforms import (
    ClassifierRewardTransform,
    CountBonusTransform,
    GoalDistanceRewardTransform,
    RNDBonusTransform,
)

N_ENVS = 4
LOW, HIGH = [-4.0, -4.0], [4.0, 4.0]


def _maze() -> PointMazeEnv:
    return PointMazeEnv("zigzag", batch_size=[N_ENVS], seed=0)


def _rollout(env, steps=6):
    torch.manual_seed(1)
    with torch.no_grad():
        return env.rollout(steps, break_when_any_done=False)


def _counts_of(positions: torch.Tensor, bins=8) -> CountBonusTransform:
    """A reference count table built by hand from the visited positions."""
    t = CountBonusTransform(LOW, HIGH, bins=bins, in_keys=["position"])
    ids = t.grid(positions.reshape(-1, 2))
    t.counts.copy_(1 + torch.bincount(ids, minlength=t.grid.num_cells).double())
    return t


def _rnd(scale=1.0) -> RNDBonusTransform:
    torch.manual_seed(0)
    return RNDBonusTransform(nn.Linear(2, 8), nn.Linear(2, 8), scale=scale)


def _distance() -> GoalDistanceRewardTransform:
    torch.manual_seed(0)
    return GoalDistanceRewardTransform(DynamicalDistance(2, hidden_sizes=(16,)), torch.tensor([3.0, 3.0]))


# ---------------------------------------------------------------------------------------------------- specs
@pytest.mark.parametrize(
    "make", [lambda: CountBonusTransform(LOW, HIGH, bins=8, in_keys=["position"]), _rnd, _distance]
)
@pytest.mark.parametrize("out_key", ["reward", "bonus"])
def test_check_env_specs(make, out_key):
    t = make()
    t.out_keys = [out_key]
    env = TransformedEnv(_maze(), t)
    check_env_specs(env)
    assert env.rollout(3)["next", out_key].shape == (N_ENVS, 3, 1)


# ---------------------------------------------------------------------------------------------------- counts
def test_count_env_counts_each_new_state_before_its_bonus():
    t = CountBonusTransform(LOW, HIGH, bins=8, in_keys=["position"])
    base = _maze()
    td = _rollout(TransformedEnv(base, t), steps=6)
    # The env's sparse reward is 0 away from the goal, so the reward is the bonus alone.
    bonus = td["next", "reward"][..., 0]
    # Recount step by step: bonus_t = 1/sqrt(1 + visits of cell(s_t+1) up to and including step t).
    grid = t.grid
    counts = torch.ones(grid.num_cells, dtype=torch.float64)
    for step in range(6):
        ids = grid(td["next", "position"][:, step])
        counts.index_add_(0, ids, torch.ones(N_ENVS, dtype=torch.float64))
        torch.testing.assert_close(bonus[:, step], counts[ids].rsqrt().float())
    torch.testing.assert_close(t.counts, counts)


def test_count_collector_postproc_counts_then_scores():
    env = _maze()
    t = CountBonusTransform(LOW, HIGH, bins=8, in_keys=["position"], scale=2.0)
    collector = Collector(env, None, frames_per_batch=N_ENVS * 5, total_frames=N_ENVS * 10, postproc=t)
    try:
        seen = []
        for batch in collector:
            seen.append(batch["next", "position"])
            ref = _counts_of(torch.cat(seen, 1))
            expected = 2.0 * ref.bonus(batch["next", "position"]).unsqueeze(-1)
            # the env's own sparse reward (0 here) plus the bonus
            torch.testing.assert_close(batch["next", "reward"], expected)
    finally:
        collector.shutdown()
    torch.testing.assert_close(t.counts, ref.counts)


def test_count_replay_buffer_counts_on_extend_and_reads_current_counts():
    t = CountBonusTransform(LOW, HIGH, bins=8, in_keys=["position"])
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(200), batch_size=8, prefetch=None)
    rb.append_transform(t)
    first = _rollout(_maze()).reshape(-1)
    rb.extend(first)
    torch.testing.assert_close(t.counts, _counts_of(first["next", "position"]).counts)
    for _ in range(3):  # sampling never counts
        rb.sample()
    torch.testing.assert_close(t.counts, _counts_of(first["next", "position"]).counts)
    second = _rollout(_maze(), steps=4).reshape(-1)
    rb.extend(second)
    ref = _counts_of(torch.cat([first["next", "position"], second["next", "position"]]))
    sample = rb.sample()
    torch.testing.assert_close(sample["next", "reward"], ref.bonus(sample["next", "position"]).unsqueeze(-1))


def test_count_stacks_after_classifier_reward_with_sac():
    torch.manual_seed(0)
    clf = MLEClassifier(2, hidden_sizes=(16,))
    chain = [
        ClassifierRewardTransform(clf, reward_type="logit", scale=0.25),
        CountBonusTransform(LOW, HIGH, bins=8, in_keys=["position"]),
    ]
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(200), batch_size=16, prefetch=None)
    for t in chain:
        rb.append_transform(t)
    env = _maze()
    rb.extend(_rollout(env).reshape(-1))
    sample = rb.sample()
    with torch.no_grad():
        expected = 0.25 * clf.logit(sample["observation"]) + chain[1].bonus(sample["next", "position"])
    torch.testing.assert_close(sample["next", "reward"][..., 0], expected)
    learner = SACLearner(2, env.action_spec_unbatched)
    assert all(math.isfinite(x) for x in learner.train(sample))


def test_count_bad_arguments():
    with pytest.raises(ValueError, match="power"):
        CountBonusTransform(LOW, HIGH, power=0)
    with pytest.raises(ValueError, match="high must exceed low"):
        CountBonusTransform(HIGH, LOW)
    t = CountBonusTransform(LOW, HIGH)
    with pytest.raises(ValueError, match=r"states must have shape \[\.\.\., 2\]"):
        t.bonus(torch.zeros(3, 5))
    with pytest.raises(ValueError, match="scale"):
        CountBonusTransform(LOW, HIGH, scale=float("nan"))


# ---------------------------------------------------------------------------------------------------- RND
def test_rnd_three_placements_agree_and_bonus_is_normalised_error():
    t = _rnd(scale=3.0)
    data = _rollout(TransformedEnv(_maze(), t))
    obs = data["observation"]
    with torch.no_grad():
        err = (t.predictor(obs) - t.target(obs)).pow(2).mean(-1)
    torch.testing.assert_close(data["next", "reward"][..., 0], 3.0 * err / t.running_std)
    unlabelled = data.clone()
    unlabelled["next", "reward"] = torch.zeros_like(unlabelled["next", "reward"])
    torch.testing.assert_close(t.clone()(unlabelled.clone())["next", "reward"], data["next", "reward"])
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(64), sampler=SamplerWithoutReplacement(), batch_size=N_ENVS * 6, prefetch=None
    )
    rb.append_transform(t.clone())
    rb.extend(unlabelled.reshape(-1))
    sample = rb.sample()
    torch.testing.assert_close(sample["next", "reward"], data["next", "reward"].reshape(-1, 1)[sample["index"]])


def test_rnd_trainer_lowers_error_on_visited_states_only():
    from tensordict import TensorDict

    from torchrl_mural.training import RNDTrainer

    torch.manual_seed(0)
    t = RNDBonusTransform(
        nn.Sequential(nn.Linear(2, 64), nn.ReLU(), nn.Linear(64, 16)),
        nn.Sequential(nn.Linear(2, 64), nn.ReLU(), nn.Linear(64, 16)),
    )
    trainer = RNDTrainer(t, lr=1e-2)
    visited = torch.rand(256, 2) - 3.0  # the start corner
    novel = torch.rand(256, 2) + 2.0  # the goal corner
    before_v, before_n = t.error(visited).mean().item(), t.error(novel).mean().item()
    for _ in range(300):
        trainer.on_batch(TensorDict({"observation": visited}, [256]))
    after_v, after_n = t.error(visited).mean().item(), t.error(novel).mean().item()
    assert after_v < 0.2 * before_v
    assert t.bonus(novel).mean() > 3 * t.bonus(visited).mean()
    assert t.running_std.item() != 1.0
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in t.target.parameters())
    del before_n, after_n


def test_rnd_bad_arguments():
    with pytest.raises(TypeError, match="nn.Modules"):
        RNDBonusTransform("a", nn.Linear(2, 2))
    with pytest.raises(ValueError, match="momentum"):
        RNDBonusTransform(nn.Linear(2, 2), nn.Linear(2, 2), momentum=0.0)


# ---------------------------------------------------------------------------------------------------- DDL reward
def test_distance_reward_is_minus_distance_to_goal_in_all_placements():
    t = _distance()
    data = _rollout(TransformedEnv(_maze(), t))
    with torch.no_grad():
        expected = -t.distance(data["observation"], torch.tensor([3.0, 3.0]))
    torch.testing.assert_close(data["next", "reward"][..., 0], expected)
    post = t.clone()(data.exclude(("next", "reward")).clone())
    torch.testing.assert_close(post["next", "reward"], data["next", "reward"])
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(64), batch_size=8, prefetch=None)
    rb.append_transform(t.clone())
    rb.extend(data.reshape(-1))
    sample = rb.sample()
    torch.testing.assert_close(sample["next", "reward"], data["next", "reward"].reshape(-1, 1)[sample["index"]])


def test_distance_reward_bad_arguments():
    d = DynamicalDistance(2, hidden_sizes=(4,))
    with pytest.raises(ValueError, match=r"goal must have shape \[2\]"):
        GoalDistanceRewardTransform(d, torch.zeros(3))
    with pytest.raises(TypeError, match="DynamicalDistance"):
        GoalDistanceRewardTransform(nn.Linear(2, 1), torch.zeros(2))
    with pytest.raises(ValueError, match="s1 must have shape"):
        d(torch.zeros(4, 3), torch.zeros(4, 2))
    with pytest.raises(ValueError, match="hidden_sizes"):
        DynamicalDistance(2, hidden_sizes=())


def test_count_env_step_counts_once_even_if_the_input_has_next():
    t = CountBonusTransform(LOW, HIGH, bins=8, in_keys=["position"])
    env = TransformedEnv(_maze(), t)
    td = env.reset()
    td = env.rand_step(td)  # td now carries "next"
    before = float(t.counts.sum())
    env.step(td.exclude("next").set("action", td["action"]).update({"next": td["next"]}))
    assert float(t.counts.sum()) == before + N_ENVS
