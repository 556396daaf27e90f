"""SACUpdater: the metric means read once per call equal the per-update losses; errors for bad input."""

from __future__ import annotations

import pytest
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.training import SAC_METRICS, SACUpdater


def _updater_and_buffer(seed: int = 0):
    torch.manual_seed(seed)
    env = PointMazeEnv("zigzag", batch_size=[4], seed=seed)
    net = torch.nn.Sequential(MLP(in_features=2, out_features=4, num_cells=[16]), NormalParamExtractor())
    actor = ProbabilisticActor(
        TensorDictModule(net, ["observation"], ["loc", "scale"]),
        ["loc", "scale"],
        spec=env.action_spec_unbatched,
        distribution_class=TanhNormal,
    )
    qvalue = ValueOperator(MLP(in_features=4, out_features=1, num_cells=[16]), ["observation", "action"])
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), batch_size=32)
    rb.extend(env.rollout(50, break_when_any_done=False).reshape(-1))
    return SACUpdater(loss, torch.optim.Adam(loss.parameters(), 3e-4), SoftUpdate(loss, tau=0.005)), rb


def test_metric_means_equal_the_per_update_losses():
    updater, rb = _updater_and_buffer()
    seen = {key: [] for key in SAC_METRICS}
    forward = updater.loss_module.forward

    def recording_forward(td):  # what each update's loss module returned
        out = forward(td)
        for key in SAC_METRICS:
            seen[key].append(float(out[key].detach()))
        return out

    updater.loss_module.forward = recording_forward
    torch.manual_seed(1)
    metrics, sample = updater.update(rb, 7)
    assert sample is not None and len(seen["alpha"]) == 7
    for key in SAC_METRICS:
        assert metrics[f"sac/{key}"] == pytest.approx(sum(seen[key]) / 7, rel=0, abs=1e-12)


def test_zero_updates_give_no_metrics_and_bad_counts_raise():
    updater, rb = _updater_and_buffer()
    assert updater.update(rb, 0) == ({}, None)
    for bad in (-1, 2.0, True):
        with pytest.raises(ValueError, match="num_updates"):
            updater.update(rb, bad)


def test_on_batch_metrics_are_averaged_and_prefixed():
    updater, rb = _updater_and_buffer()
    calls = []

    def on_batch(sample):
        calls.append(len(sample))
        return {"rnd/loss": float(len(calls)), "bonus": 2.0}

    metrics, _ = updater.update(rb, 4, on_batch=on_batch)
    assert calls == [32] * 4
    assert metrics["rnd/loss"] == pytest.approx((1 + 2 + 3 + 4) / 4) and metrics["sac/bonus"] == 2.0


def test_a_non_finite_loss_stops_before_the_optimizer_step():
    updater, rb = _updater_and_buffer()
    before = [p.detach().clone() for p in updater.loss_module.parameters()]
    rb.storage._storage["next", "reward"][:] = float("nan")
    with pytest.raises(FloatingPointError, match="epoch 7, update 0"):
        updater.update(rb, 3, epoch=7)
    assert all(torch.equal(a, p.detach()) for a, p in zip(before, updater.loss_module.parameters()))
