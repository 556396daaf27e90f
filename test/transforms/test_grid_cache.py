"""GridRewardCache: the learned reward read from a grid rebuilt after each model update."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_mural.training import RewardLearner, RewardPipeline
from torchrl_mural.transforms import GridRewardCache, StateRewardTransform
from torchrl_mural.transforms.grid_cache import multilinear_interpolate


class Quadratic(StateRewardTransform):
    """r(x) = w * |x|^2: a model whose weight ``w`` changes when 'trained'."""

    def __init__(self, w: float = 1.0):
        super().__init__(score="state")
        self.w = w

    def reward(self, x):
        return (self.w * x.pow(2).sum(-1, keepdim=True)).to(torch.float32)


@pytest.mark.parametrize("d", [1, 2, 3])
def test_multilinear_interpolation_is_exact_on_affine_functions(d):
    g = torch.Generator().manual_seed(d)
    low, high = -torch.rand(d, generator=g) - 1, torch.rand(d, generator=g) + 1
    a, b = torch.randn(d, generator=g), 0.7
    axes = [torch.linspace(float(lo), float(hi), 6) for lo, hi in zip(low, high)]
    nodes = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1)
    table = nodes @ a + b
    x = low + (high - low) * torch.rand(100, d, generator=g)
    torch.testing.assert_close(multilinear_interpolate(table, low, high, x), x @ a + b, atol=1e-5, rtol=1e-5)
    outside = high + 1.0  # clamped to the box: the value at its nearest corner
    torch.testing.assert_close(multilinear_interpolate(table, low, high, outside[None]), (high @ a + b)[None])


def test_cache_equals_the_exact_reward_on_the_nodes_and_converges_between_them():
    low, high = -torch.ones(2) * 4, torch.ones(2) * 4
    x = torch.rand(500, 2) * 8 - 4
    errors = []
    for bins in (8, 32, 128):
        cache = GridRewardCache(Quadratic(), low, high, bins=bins)
        nodes = cache.nodes()
        torch.testing.assert_close(cache.reward(nodes), Quadratic().reward(nodes), atol=1e-4, rtol=1e-5)
        errors.append(float((cache.reward(x) - Quadratic().reward(x)).abs().max()))
    # bilinear error of |x|^2 on a cell of width h is at most 2 (h/2)^2: it shrinks 16x per 4x more bins
    assert errors[0] > errors[1] > errors[2] and errors[1] <= 2 * (8 / 32 / 2) ** 2 + 1e-5


class FlipWeight(RewardLearner):
    def __init__(self, transform):
        self.transform = transform

    def step(self, epoch):
        self.transform.w += 1.0
        return {"flip/w": self.transform.w}

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass


def test_the_pipeline_rebuilds_the_grid_after_the_model_changes_and_samples_read_it():
    exact = Quadratic(1.0)
    cache = GridRewardCache(exact, -torch.ones(2), torch.ones(2), bins=4)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), batch_size=8)
    rb.extend(TensorDict({"observation": torch.full((10, 2), 0.5), "next": {"reward": torch.zeros(10, 1)}}, [10]))
    pipeline = RewardPipeline([cache], {"w": FlipWeight(exact)}, placement="replay_buffer", replay_buffer=rb)
    assert torch.allclose(rb.sample()["next", "reward"], torch.full((8, 1), 0.5))  # first table built lazily
    pipeline.step(0)
    assert torch.allclose(rb.sample()["next", "reward"], torch.full((8, 1), 0.5))  # stale until after_update
    pipeline.after_update()
    assert torch.allclose(rb.sample()["next", "reward"], torch.full((8, 1), 1.0)) and cache.refreshes == 2
    assert "table" not in cache.state_dict()  # rebuilt from the loaded model, never stored


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"bins": 0}, "bins must be an int >= 1"),
        ({"low": torch.ones(2)}, "high > low"),
        ({"low": -torch.ones(7), "high": torch.ones(7), "bins": 64}, "too large"),
    ],
)
def test_bad_arguments_are_refused(kwargs, match):
    args = {"low": -torch.ones(2), "high": torch.ones(2), "bins": 8, **kwargs}
    with pytest.raises(ValueError, match=match):
        GridRewardCache(Quadratic(), args.pop("low"), args.pop("high"), **args)


def test_states_of_the_wrong_width_are_refused():
    with pytest.raises(ValueError, match=r"states must have shape \[\.\.\., 2\]"):
        GridRewardCache(Quadratic(), -torch.ones(2), torch.ones(2)).reward(torch.zeros(3, 5))
