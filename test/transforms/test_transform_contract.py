"""TorchRL's transform contract, run over every reward transform with a fitted model, on three kinds of env.

The cases are the checks TorchRL's own suite runs on its transforms: a single env, Compose, SerialEnv inside and on
top, ParallelEnv inside (the maze only: worker processes are slow to start), clone, a state_dict round trip through
``torch.save`` and a ``weights_only`` load into an unfitted twin, a replay buffer, a collector postproc, batch
independence and bad input. The envs: ``PointMazeEnv`` (float32), gymnasium ``Pendulum-v1`` (float32) and dm_control
``point_mass`` (float64 observations and reward, no ``DoubleToFloat``).
"""

from __future__ import annotations

import copy
import io
import pickle

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, ParallelEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_mural.data import GridDiscretizer
from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.nml import MetaNML, MLEClassifier, NaiveCNML, TabularCNML
from torchrl_mural.nml.mle import make_mlp
from torchrl_mural.objectives import DynamicalDistance
from torchrl_mural.transforms import (
    ClassifierRewardTransform,
    CountBonusTransform,
    GoalDistanceRewardTransform,
    MetaNMLRewardTransform,
    OracleDistanceRewardTransform,
    RNDBonusTransform,
)


# ----------------------------------------------------------------------------------------------------------- envs
def make_maze():
    return PointMazeEnv("zigzag", seed=0)


def make_pendulum():
    from torchrl.envs import GymEnv

    return GymEnv("Pendulum-v1")


def make_point_mass():
    from torchrl.envs import DMControlEnv

    return DMControlEnv("point_mass", "easy")


# name -> (factory, classifier key, its dim, a box holding its states)
ENVS = {
    "maze": (make_maze, "observation", 2, (-4.0, 4.0)),
    "pendulum": (make_pendulum, "observation", 3, (-8.0, 8.0)),
    "point_mass": (make_point_mass, "position", 2, (-0.3, 0.3)),
}


# ----------------------------------------------------------------------------------------------------- transforms
def _data(d: int, low: float, high: float):
    g = torch.Generator().manual_seed(0)
    positives = low + (high - low) * (0.9 + 0.05 * torch.rand(16, d, generator=g))
    negatives = low + (high - low) * 0.5 * torch.rand(64, d, generator=g)
    return positives, negatives


def build(name: str, env_name: str, *, fitted: bool = True):
    """The transform ``name`` for ``env_name``'s classifier key, with its model fitted on a small set (or not)."""
    _, key, d, (low, high) = ENVS[env_name]
    positives, negatives = _data(d, low, high)
    torch.manual_seed(1)  # the same initial weights for a fitted transform and its unfitted twin
    keys = dict(in_keys=[key])
    if name == "meta_nml":
        model = MetaNML(
            d,
            hidden_sizes=(16, 16),
            num_query_points=8,
            num_pool_positives=16,
            num_pool_negatives=16,
            adaptation_batch_size=8,
            tasks_per_step=4,
        )
        if fitted:
            model.fit(positives, negatives, num_steps=3)
        return MetaNMLRewardTransform(model, **keys)
    if name == "mle":
        model = MLEClassifier(d, hidden_sizes=(16,))
        if fitted:
            model.fit(positives, negatives, num_steps=3)
        return ClassifierRewardTransform(model, reward_type="logit", **keys)
    if name == "tabular":
        model = TabularCNML(discretizer=GridDiscretizer(torch.full((d,), low), torch.full((d,), high), 4))
        if fitted:
            model.fit(positives, negatives)
        return ClassifierRewardTransform(model, **keys)
    if name == "naive_cnml":
        model = NaiveCNML(make_mlp(d, (8,), 2), d, steps_per_query=5, lr=0.05)
        if fitted:
            model.fit(positives[:4], negatives[:8])
        return ClassifierRewardTransform(model, reward_type="log_prob", **keys)
    if name == "goal_distance":
        return GoalDistanceRewardTransform(DynamicalDistance(d, hidden_sizes=(16,)), positives[0], **keys)
    if name == "count":
        t = CountBonusTransform(torch.full((d,), low), torch.full((d,), high), 5, **keys)
        if fitted:
            t.observe(negatives)
        return t
    if name == "rnd":
        return RNDBonusTransform(make_mlp(d, (16,), 4), make_mlp(d, (16,), 4), **keys)
    if name == "oracle":
        return OracleDistanceRewardTransform()
    raise ValueError(name)


TRANSFORMS = ["meta_nml", "mle", "tabular", "naive_cnml", "goal_distance", "count", "rnd", "oracle"]
# The oracle reads the maze distance: it has no meaning on envs without a goal distance.
PAIRS = [(t, e) for t in TRANSFORMS for e in ENVS if t != "oracle" or e == "maze"]


class _Factory:
    """A picklable env factory (ParallelEnv ships it to its workers): base env + a copy of the transform."""

    def __init__(self, env_name: str, transform) -> None:
        self.env_name, self.transform = env_name, transform

    def __call__(self):
        return TransformedEnv(ENVS[self.env_name][0](), copy.deepcopy(self.transform))


def _rewards_of(transform, data):
    """Rewards of ``data`` from a copy of ``transform`` (a count bonus counts what it scores; meta-NML draws its
    adaptation minibatch from the RNG, seeded here)."""
    torch.manual_seed(0)
    return copy.deepcopy(transform).forward(data.clone())["next", "reward"]


@pytest.fixture(scope="module")
def rollouts():
    """One short rollout of each base env (random actions), shared by the cases that only score transitions."""
    torch.manual_seed(0)
    return {name: make().rollout(6, break_when_any_done=False) for name, (make, *_rest) in ENVS.items()}


# ----------------------------------------------------------------------------------------------------------- cases
@pytest.mark.parametrize("name, env_name", PAIRS)
def test_single_env_specs_and_reward_dtype(name, env_name):
    env = TransformedEnv(ENVS[env_name][0](), build(name, env_name))
    check_env_specs(env)
    td = env.rollout(4)
    reward = td["next", "reward"]
    assert reward.dtype == env.reward_spec.dtype and torch.isfinite(reward).all()


@pytest.mark.parametrize("name, env_name", PAIRS)
def test_inside_compose(name, env_name):
    env = TransformedEnv(ENVS[env_name][0](), Compose(StepCounter(max_steps=5), build(name, env_name)))
    check_env_specs(env)


@pytest.mark.parametrize("name, env_name", PAIRS)
def test_serial_env_inside_and_on_top(name, env_name):
    t = build(name, env_name)
    check_env_specs(SerialEnv(2, _Factory(env_name, t)))
    check_env_specs(TransformedEnv(SerialEnv(2, ENVS[env_name][0]), copy.deepcopy(t)))


@pytest.mark.parametrize("name", TRANSFORMS)
def test_parallel_env_inside_workers(name):
    """A learned reward is refused inside the workers (a pickled copy of its model never sees the main process's
    fits); the ground-truth oracle reward has no model and runs there."""
    if name != "oracle":
        with pytest.raises(RuntimeError, match=r"cannot score inside a ParallelEnv worker"):
            ParallelEnv(2, _Factory("maze", build(name, "maze")), mp_start_method="fork")
        return
    env = ParallelEnv(2, _Factory("maze", build(name, "maze")), mp_start_method="fork")
    try:
        td = env.rollout(3)
        assert td["next", "reward"].shape == (2, 3, 1) and torch.isfinite(td["next", "reward"]).all()
    finally:
        env.close()


@pytest.mark.parametrize("name, env_name", PAIRS)
def test_clone_pickle_and_deepcopy_score_alike(name, env_name, rollouts):
    t = build(name, env_name)
    data = rollouts[env_name]
    expected = _rewards_of(t, data)
    for other in (t.clone(), copy.deepcopy(t), pickle.loads(pickle.dumps(t))):
        torch.testing.assert_close(_rewards_of(other, data), expected)


@pytest.mark.parametrize("name, env_name", PAIRS)
def test_state_dict_round_trip_with_weights_only_load(name, env_name, rollouts):
    t = build(name, env_name)
    buf = io.BytesIO()
    torch.save(t.state_dict(), buf)
    buf.seek(0)
    twin = build(name, env_name, fitted=False)
    twin.load_state_dict(torch.load(buf, weights_only=True))
    data = rollouts[env_name]
    torch.testing.assert_close(_rewards_of(twin, data), _rewards_of(t, data), rtol=0, atol=0)


@pytest.mark.parametrize("name, env_name", PAIRS)
def test_replay_buffer_placement(name, env_name, rollouts):
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), batch_size=5)
    rb.append_transform(build(name, env_name))
    rb.extend(rollouts[env_name].reshape(-1))
    sample = rb.sample()
    assert sample["next", "reward"].shape == (5, 1) and torch.isfinite(sample["next", "reward"]).all()
    assert sample["next", "reward"].dtype == rollouts[env_name]["next", "reward"].dtype


@pytest.mark.parametrize("name, env_name", PAIRS)
def test_collector_postproc(name, env_name):
    collector = Collector(ENVS[env_name][0](), None, frames_per_batch=8, total_frames=8, postproc=build(name, env_name))
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    assert batch["next", "reward"].shape[-1] == 1 and torch.isfinite(batch["next", "reward"]).all()


# A count bonus counts a whole batch before reading it: by design its rows are not independent.
@pytest.mark.parametrize("name, env_name", [(t, e) for t, e in PAIRS if t != "count"])
def test_batch_independence(name, env_name, rollouts):
    t = build(name, env_name)
    data = rollouts[env_name]
    together = _rewards_of(t, data)
    alone = torch.stack([_rewards_of(t, data[i : i + 1])[0] for i in range(data.shape[0])])
    torch.testing.assert_close(alone, together, rtol=0, atol=1e-6)


@pytest.mark.parametrize("name, env_name", [(t, e) for t, e in PAIRS if t != "oracle"])
def test_bad_input_is_a_clear_error(name, env_name, rollouts):
    t = build(name, env_name)
    key = ENVS[env_name][1]
    data = rollouts[env_name].clone()
    with pytest.raises(KeyError):
        t.forward(data.exclude(key, ("next", key)))
    data[key] = torch.full_like(data[key], float("nan"))
    data["next", key] = torch.full_like(data["next", key], float("nan"))
    with pytest.raises(ValueError, match="non-finite"):
        t.forward(data)
