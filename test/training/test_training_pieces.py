"""Classifier schedule, evaluation and checkpoints of the training loop."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_mural.data import GridDiscretizer
from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.nml import MLEClassifier, TabularCNML
from torchrl_mural.training import ClassifierTrainer, evaluate_policy, has_checkpoint, load_checkpoint, save_checkpoint


def _buffer(states: torch.Tensor) -> TensorDictReplayBuffer:
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), batch_size=8)
    rb.extend(TensorDict({"observation": states}, batch_size=[len(states)]))
    return rb


def test_trainer_counts_every_state_for_tabular_cnml():
    grid = GridDiscretizer(torch.tensor([-4.0, -4.0]), torch.tensor([4.0, 4.0]), 4)
    clf = TabularCNML(discretizer=grid)
    visited = torch.tensor([[-3.5, -3.5]]).repeat(10, 1)
    trainer = ClassifierTrainer(clf, torch.tensor([[3.5, 3.5]]), _buffer(visited), negatives_per_fit=None, num_steps=None)
    diagnostics = trainer.step(epoch=0)
    # Theorem 1 on the visited cell: 10 negatives, no positive -> 1 / 12; the goal cell: 1 positive -> 2 / 3.
    assert diagnostics["classifier/p_success_visited"] == pytest.approx(1 / 12)
    assert diagnostics["classifier/p_success_goal"] == pytest.approx(2 / 3)


def test_trainer_schedule_and_steps():
    clf = MLEClassifier(2, hidden_sizes=(8,))
    calls = []
    original = clf.fit

    def spy(positives, negatives, **kwargs):
        calls.append((len(negatives), kwargs))
        return original(positives, negatives, **kwargs)

    clf.fit = spy
    trainer = ClassifierTrainer(
        clf, torch.randn(5, 2), _buffer(torch.randn(50, 2)), every_epochs=2, num_steps=3, initial_num_steps=7,
        negatives_per_fit=20,
    )
    for epoch in range(5):
        trainer.step(epoch)
    assert calls == [(20, {"num_steps": 7}), (20, {"num_steps": 3}), (20, {"num_steps": 3})]
    assert trainer.num_fits == 3


@pytest.mark.parametrize(
    "kwargs, match",
    [({"every_epochs": 0}, "every_epochs"), ({"negatives_per_fit": 0}, "negatives_per_fit"), ({"num_steps": 0}, "num_steps")],
)
def test_trainer_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ClassifierTrainer(MLEClassifier(2, hidden_sizes=(8,)), torch.randn(5, 2), _buffer(torch.randn(5, 2)), **kwargs)


def test_trainer_rejects_bad_success_examples_and_empty_buffer():
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    with pytest.raises(ValueError, match="success_examples"):
        ClassifierTrainer(MLEClassifier(2, hidden_sizes=(8,)), torch.randn(5, 3), rb)
    trainer = ClassifierTrainer(MLEClassifier(2, hidden_sizes=(8,)), torch.randn(5, 2), rb)
    with pytest.raises(RuntimeError, match="empty"):
        trainer.step(0)


def test_evaluate_policy_scores_final_states():
    env = PointMazeEnv("open", batch_size=[2])
    goal = torch.tensor(env.layout.goal)

    def towards_goal(obs):
        return (goal - obs).clamp(-1, 1)

    metrics, rollout = evaluate_policy(TensorDictModule(towards_goal, ["observation"], ["action"]), env, max_steps=30)
    assert metrics["eval/success_rate"] == 1.0 and metrics["eval/final_distance"] < 0.5
    assert rollout.batch_size == torch.Size([2, 30])
    metrics, _ = evaluate_policy(TensorDictModule(lambda o: torch.zeros_like(o), ["observation"], ["action"]), env, max_steps=5)
    assert metrics["eval/success_rate"] == 0.0


def test_checkpoint_round_trip_keeps_the_previous_one_on_failure(tmp_path):
    rb = _buffer(torch.arange(20.0).reshape(10, 2))
    save_checkpoint(tmp_path, {"epoch": 3, "weights": torch.ones(2)}, rb)
    assert has_checkpoint(tmp_path)
    fresh = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    state = load_checkpoint(tmp_path, fresh)
    assert state["epoch"] == 3 and len(fresh) == 10
    assert torch.equal(fresh.storage[:10]["observation"], torch.arange(20.0).reshape(10, 2))

    class Unpicklable:
        def __reduce__(self):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        save_checkpoint(tmp_path, {"epoch": 4, "bad": Unpicklable()})
    assert load_checkpoint(tmp_path)["epoch"] == 3
    with pytest.raises(FileNotFoundError, match="No checkpoint"):
        load_checkpoint(tmp_path / "missing")
