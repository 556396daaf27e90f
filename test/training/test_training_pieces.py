"""Classifier schedule, evaluation and checkpoints of the training loop."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_mural.data import GridDiscretizer
from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.nml import MetaNML, MLEClassifier, TabularCNML
from torchrl_mural.training import (
    CheckpointError,
    ClassifierTrainer,
    evaluate_policy,
    has_checkpoint,
    latest_checkpoint,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)


def _buffer(states: torch.Tensor) -> TensorDictReplayBuffer:
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), batch_size=8)
    rb.extend(TensorDict({"observation": states}, batch_size=[len(states)]))
    return rb


def test_trainer_counts_every_state_for_tabular_cnml():
    grid = GridDiscretizer(torch.tensor([-4.0, -4.0]), torch.tensor([4.0, 4.0]), 4)
    clf = TabularCNML(discretizer=grid)
    visited = torch.tensor([[-3.5, -3.5]]).repeat(10, 1)
    trainer = ClassifierTrainer(
        clf, torch.tensor([[3.5, 3.5]]), _buffer(visited), negatives_per_fit=None, fit_steps=None
    )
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
        clf,
        torch.randn(5, 2),
        _buffer(torch.randn(50, 2)),
        every_epochs=2,
        fit_steps=3,
        initial_fit_steps=7,
        negatives_per_fit=20,
    )
    for epoch in range(5):
        trainer.step(epoch)
    assert calls == [(20, {"num_steps": 7}), (20, {"num_steps": 3}), (20, {"num_steps": 3})]
    assert trainer.num_fits == 3


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"every_epochs": 0}, "every_epochs"),
        ({"negatives_per_fit": 0}, "negatives_per_fit"),
        ({"fit_steps": 0}, "fit_steps"),
    ],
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
    metrics, _ = evaluate_policy(
        TensorDictModule(lambda o: torch.zeros_like(o), ["observation"], ["action"]), env, max_steps=5
    )
    assert metrics["eval/success_rate"] == 0.0


def test_checkpoint_pruning_spares_preserved_snapshots(tmp_path):
    for step in range(1, 6):
        save_checkpoint(tmp_path, {"epoch": step}, step=step, keep=2, preserve=(2,))
    kept = sorted(p.name for p in tmp_path.glob("ckpt_*"))
    assert kept == ["ckpt_000000002", "ckpt_000000004", "ckpt_000000005"]
    assert latest_checkpoint(tmp_path).name == "ckpt_000000005"
    assert load_checkpoint(tmp_path, step=2)["epoch"] == 2 and load_checkpoint(tmp_path)["epoch"] == 5
    with pytest.raises(FileNotFoundError, match="step 3"):
        load_checkpoint(tmp_path, step=3)


def test_checkpoint_round_trip_keeps_the_previous_one_on_failure(tmp_path):
    rb = _buffer(torch.arange(20.0).reshape(10, 2))
    save_checkpoint(tmp_path, {"epoch": 3, "weights": torch.ones(2)}, rb, step=3)
    assert has_checkpoint(tmp_path)
    fresh = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    state = load_checkpoint(tmp_path, fresh)
    assert state["epoch"] == 3 and len(fresh) == 10
    assert torch.equal(fresh.storage[:10]["observation"], torch.arange(20.0).reshape(10, 2))

    class Unpicklable:
        def __reduce__(self):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        save_checkpoint(tmp_path, {"epoch": 4, "bad": Unpicklable()}, step=4)
    assert load_checkpoint(tmp_path)["epoch"] == 3
    assert not any(p.name.endswith(".tmp") for p in tmp_path.iterdir())
    with pytest.raises(FileNotFoundError, match="No checkpoint"):
        load_checkpoint(tmp_path / "missing")


class _Payload:
    """An object whose unpickling would run code: checkpoints must refuse it."""

    def __reduce__(self):
        return (print, ("code ran",))


def test_checkpoint_refuses_objects_that_need_code_to_load(tmp_path):
    save_checkpoint(tmp_path, {"epoch": 1}, step=1)
    with pytest.raises(TypeError, match="weights_only=True"):
        save_checkpoint(tmp_path, {"epoch": 2, "payload": _Payload()}, step=2)
    assert load_checkpoint(tmp_path)["epoch"] == 1
    # A file planted by hand is not executed either.
    torch.save({"payload": _Payload()}, latest_checkpoint(tmp_path) / "state.pt")
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(tmp_path)


def test_truncated_checkpoint_is_a_clear_error_and_the_previous_one_survives(tmp_path):
    rb = _buffer(torch.zeros(4, 2))
    for step in (1, 2, 3):
        save_checkpoint(tmp_path, {"epoch": step, "w": torch.full((100,), float(step))}, rb, step=step, keep=2)
    assert sorted(p.name for p in tmp_path.glob("ckpt_*")) == ["ckpt_000000002", "ckpt_000000003"]
    newest = latest_checkpoint(tmp_path) / "state.pt"
    newest.write_bytes(newest.read_bytes()[:50])
    with pytest.raises(
        CheckpointError, match=r"ckpt_000000003.*earlier checkpoints still on disk: \['ckpt_000000002'\]"
    ):
        load_checkpoint(tmp_path)
    assert torch.load(tmp_path / "ckpt_000000002" / "state.pt", weights_only=True)["epoch"] == 2


def test_rng_state_round_trip_is_safe_to_load(tmp_path):
    import random

    import numpy as np

    state = rng_state()
    a = (torch.rand(3), np.random.rand(3), random.random())
    torch.save(state, tmp_path / "rng.pt")
    set_rng_state(torch.load(tmp_path / "rng.pt", weights_only=True))
    b = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def test_replay_buffer_dump_holds_no_pickle_and_a_planted_one_is_refused(tmp_path):
    rb = _buffer(torch.zeros(4, 2))
    path = save_checkpoint(tmp_path, {"epoch": 1}, rb, step=1)
    assert not list(path.rglob("*.pkl"))
    (path / "replay_buffer" / "prefetch.pkl").write_bytes(b"not to be unpickled")
    with pytest.raises(CheckpointError, match="refusing to load"):
        load_checkpoint(tmp_path, TensorDictReplayBuffer(storage=LazyTensorStorage(10)))


def test_pruning_keeps_this_runs_checkpoints_and_latest_falls_back(tmp_path):
    # Leftovers of an older, longer run with higher step numbers must not evict the new run's checkpoints.
    for step in (140, 150):
        save_checkpoint(tmp_path, {"epoch": step}, step=step)
    for step in (10, 20, 30):
        save_checkpoint(tmp_path, {"epoch": step}, step=step, keep=2)
    names = sorted(p.name for p in tmp_path.glob("ckpt_*"))
    assert "ckpt_000000020" in names and "ckpt_000000030" in names and "ckpt_000000010" not in names
    assert load_checkpoint(tmp_path)["epoch"] == 30
    # `latest` naming a folder that is gone: the newest complete checkpoint is used.
    (tmp_path / "latest").write_text("ckpt_000000999")
    assert latest_checkpoint(tmp_path).name == "ckpt_000000150"


def test_heldout_goal_diagnostic_is_logged_without_touching_the_random_stream():
    def run(heldout):
        torch.manual_seed(0)
        clf = MetaNML(
            2,
            hidden_sizes=(8,),
            num_pool_positives=16,
            num_pool_negatives=16,
            num_query_points=4,
            adaptation_batch_size=8,
            outer_batch_size=8,
            tasks_per_step=2,
        )
        trainer = ClassifierTrainer(
            clf,
            torch.randn(10, 2) + 3,
            _buffer(torch.randn(40, 2)),
            fit_steps=1,
            negatives_per_fit=16,
            heldout_examples=heldout,
        )
        return trainer.step(0), torch.rand(3)

    plain, after_plain = run(None)
    with_heldout, after_heldout = run(torch.randn(6, 2) + 3)
    assert "classifier/p_success_goal_heldout" not in plain
    assert 0 < with_heldout.pop("classifier/p_success_goal_heldout") < 1
    assert with_heldout == plain and torch.equal(after_plain, after_heldout)
