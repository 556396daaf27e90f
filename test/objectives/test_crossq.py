"""``optim.loss=crossq``: the batch-renormalised critic (the formula, its capped warm-up), the loss and optimizer the
script builds, and the updater's delayed actor steps."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.objectives import CrossQLoss

from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.modules import CappedBatchRenorm1d, batch_renorm_mlp
from torchrl_mural.training import SACUpdater

CONF = Path(__file__).resolve().parents[2] / "conf"


def _renorm_reference(x, mean, var, weight, bias, *, eps, max_r, max_d, factor):
    """Batch renormalisation (Ioffe, 2017) written out: the batch's statistics, corrected by ``r`` and ``d``
    towards the running ones, with the warm-up factor on the corrections."""
    b_mean, b_std = x.mean(0), (x.var(0, unbiased=False) + eps).sqrt()
    std = (var + eps).sqrt()
    r = (b_std / std).clamp(1 / max_r, max_r)
    d = ((b_mean - mean) / std).clamp(-max_d, max_d)
    r, d = 1 + (r - 1) * factor, d * factor
    return weight * ((x - b_mean) / b_std * r + d) + bias


def test_batch_renorm_is_the_formula_and_its_warmup_factor_stays_at_one():
    torch.manual_seed(0)
    norm = CappedBatchRenorm1d(3, warmup_steps=4, momentum=0.1)
    with torch.no_grad():
        norm.weight.copy_(torch.tensor([1.0, 2.0, 0.5]))
        norm.bias.copy_(torch.tensor([0.0, -1.0, 0.3]))
    for _ in range(13):  # past 3x the warm-up: TorchRL 0.15's counter alone would give a factor of 3
        norm(torch.randn(16, 3) * 2 + 1)
    assert int(norm.num_batches_tracked) == 4
    x = torch.randn(16, 3) * 3 - 2  # a batch far from the running statistics: r and d are clamped
    mean, var = norm.running_mean.clone(), norm.running_var.clone()
    expected = _renorm_reference(
        x, mean, var, norm.weight.detach(), norm.bias.detach(), eps=norm.eps, max_r=3.0, max_d=5.0, factor=1
    )
    torch.testing.assert_close(norm(x).detach(), expected)
    # the running statistics moved by momentum toward the batch's (unbiased variance)
    torch.testing.assert_close(norm.running_mean, mean + 0.1 * (x.mean(0) - mean))
    torch.testing.assert_close(norm.running_var, var + 0.1 * (x.var(0, unbiased=True) - var))
    # eval mode: the running statistics alone, and nothing learned
    norm.eval()
    y = torch.randn(5, 3)
    expected = norm.weight * (y - norm.running_mean) / (norm.running_var + norm.eps).sqrt() + norm.bias
    torch.testing.assert_close(norm(y), expected)
    assert int(norm.num_batches_tracked) == 4


@pytest.mark.parametrize("smooth", [False, True])
def test_batch_renorm_matches_torchrls_until_its_counter_passes_the_cap(smooth):
    """The same outputs, gradients and running statistics as torchrl.modules.BatchRenorm1d while TorchRL's warm-up
    factor is still right (up to 1: fewer than 2x warmup_steps batches, or warmup_steps + 1 when smooth), in training
    and eval mode."""
    from torchrl.modules import BatchRenorm1d

    torch.manual_seed(0)
    ours = CappedBatchRenorm1d(4, warmup_steps=5, momentum=0.2, smooth=smooth)
    theirs = BatchRenorm1d(4, warmup_steps=5, momentum=0.2, smooth=smooth)
    for step in range(6 if smooth else 9):
        x = (torch.randn(32, 4) * (1 + step) + step).requires_grad_()
        out_ours, out_theirs = ours(x), theirs(x)
        torch.testing.assert_close(out_ours, out_theirs, rtol=1e-5, atol=1e-5)
        (g_ours,) = torch.autograd.grad(out_ours.square().sum(), x)
        (g_theirs,) = torch.autograd.grad(out_theirs.square().sum(), x)
        torch.testing.assert_close(g_ours, g_theirs, rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(ours.running_mean, theirs.running_mean)
        torch.testing.assert_close(ours.running_var, theirs.running_var)
    ours.eval(), theirs.eval()
    x = torch.randn(6, 4) * 3
    torch.testing.assert_close(ours(x), theirs(x))
    with pytest.raises(ValueError, match=r"CappedBatchRenorm1d expects inputs of shape \(batch, 4\), got \(6, 3\)"):
        ours(torch.randn(6, 3))
    ours.train()
    with pytest.raises(ValueError, match=r"needs batches of 2 or more in training mode, got 1"):
        ours(torch.randn(1, 4))


def test_batch_renorm_warmup_is_plain_batch_norm():
    norm = CappedBatchRenorm1d(2, warmup_steps=100)
    x = torch.randn(32, 2) * 4 + 3
    out = norm(x).detach()
    torch.testing.assert_close(out.mean(0), torch.zeros(2), atol=1e-5, rtol=0)
    torch.testing.assert_close(out.std(0, unbiased=False), torch.ones(2), atol=1e-4, rtol=0)


def test_batch_renorm_mlp_layout_and_bad_input():
    net = batch_renorm_mlp(6, [8, 4], momentum=0.05, warmup_steps=7)
    kinds = [type(m).__name__ for m in net]
    assert kinds == [
        "CappedBatchRenorm1d", "Linear", "ReLU", "CappedBatchRenorm1d", "Linear", "ReLU", "CappedBatchRenorm1d",
        "Linear",
    ]  # fmt: skip
    assert net[0].num_features == 6 and net[3].num_features == 8 and net[-1].out_features == 1
    assert net[0].momentum == 0.05 and net[0].warmup_steps == 7
    with pytest.raises(ValueError, match=r"in_features must be a positive int, got 0"):
        batch_renorm_mlp(0, [8])
    with pytest.raises(ValueError, match=r"hidden_sizes must be a non-empty list of positive ints, got \[\]"):
        batch_renorm_mlp(4, [])
    with pytest.raises(ValueError, match=r"momentum must be in \(0, 1\], got 0.0"):
        batch_renorm_mlp(4, [8], momentum=0.0)
    with pytest.raises(ValueError, match=r"warmup_steps must be an int >= 0, got -1"):
        batch_renorm_mlp(4, [8], warmup_steps=-1)


def _crossq(builders, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = builders.resolve_config(compose("config", overrides=["optim.loss=crossq", *overrides]))
    torch.manual_seed(0)
    actor, qvalue = builders.make_sac_agent(cfg, PointMazeEnv("zigzag", batch_size=[4]))
    loss, target_updater = builders.make_loss(cfg, actor, qvalue)
    return cfg, loss, target_updater


def _replay(n: int = 256) -> TensorDictReplayBuffer:
    g = torch.Generator().manual_seed(1)
    data = TensorDict(
        {
            "observation": torch.rand(n, 2, generator=g) * 8 - 4,
            "action": torch.rand(n, 2, generator=g) * 2 - 1,
            "next": {
                "observation": torch.rand(n, 2, generator=g) * 8 - 4,
                "reward": torch.rand(n, 1, generator=g),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
                "done": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        [n],
    )
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(n), batch_size=32)
    rb.extend(data)
    return rb


def test_the_script_builds_crossq_without_targets_and_with_its_adam(builders):
    cfg, loss, target_updater = _crossq(builders)
    assert isinstance(loss, CrossQLoss) and target_updater is None
    assert builders.policy_delay(cfg) == 3
    assert all(isinstance(m, CappedBatchRenorm1d) for m in loss.qvalue_network.module.net[::3])
    # the fake batch of make_sac_agent taught the critic nothing
    flat = loss.qvalue_network_params.flatten_keys()
    assert all(int(v.max()) == 0 for k, v in flat.items() if k.endswith("num_batches_tracked"))
    optimizer = builders.make_optimizer(cfg, loss)
    assert [g["betas"] for g in optimizer.param_groups] == [(0.5, 0.999), (0.5, 0.999), (0.9, 0.999)]
    optimized = {id(p) for group in optimizer.param_groups for p in group["params"]}
    statistics = [v for k, v in flat.items() if "running" in k or "tracked" in k]
    assert statistics and not any(id(v) in optimized for v in statistics)
    assert all(p.requires_grad for group in optimizer.param_groups for p in group["params"])
    # (a layer-normed critic and a bad policy delay are rows of docs/bad-input.md)


def test_delayed_actor_steps_and_their_phase_across_a_resume(builders):
    """policy_delay=3: the critic moves at every update, the actor and temperature at updates 0, 3, 6, ...; the
    running statistics are learned; the count is saved so that a resumed run keeps the phase."""
    cfg, loss, _ = _crossq(builders)
    updater = SACUpdater(loss, builders.make_optimizer(cfg, loss), None, policy_delay=3)
    rb = _replay()

    def snapshot():
        actor = torch.cat([p.detach().flatten().clone() for p in loss.actor_network_params.flatten_keys().values()])
        critic = [  # the MLP's weights and running statistics (the Fourier encoder's frequencies are fixed)
            v.detach().clone() for k, v in loss.qvalue_network_params.flatten_keys().items() if ".net." in k
        ]
        return actor, critic, loss.log_alpha.detach().clone()

    moved_actor, moved_critic = [], []
    for _ in range(5):
        actor, critic, alpha = snapshot()
        metrics, _ = updater.update(rb, 1)
        new_actor, new_critic, new_alpha = snapshot()
        moved_actor.append(not torch.equal(actor, new_actor))
        assert moved_actor[-1] == (not torch.equal(alpha, new_alpha))
        moved_critic.append(all(not torch.equal(a, b) for a, b in zip(critic, new_critic) if a.is_floating_point()))
        assert ("sac/loss_actor" in metrics) == moved_actor[-1]
    assert moved_actor == [True, False, False, True, False] and all(moved_critic)
    state = updater.state_dict()
    assert state["num_updates"] == 5
    _, fresh, _ = _crossq(builders)  # a new loss and optimizer, as a resumed run builds them
    resumed = SACUpdater(fresh, builders.make_optimizer(cfg, fresh), None, policy_delay=3)
    resumed.load_state_dict(state)
    for key, value in loss.qvalue_network_params.flatten_keys().items():  # weights and running statistics
        assert torch.equal(fresh.qvalue_network_params.flatten_keys()[key], value), key
    assert resumed.optimizer.state_dict()["state"].keys() == updater.optimizer.state_dict()["state"].keys()
    loss = fresh
    actor, _, _ = snapshot()
    resumed.update(rb, 1)  # update 5: critic only
    assert torch.equal(actor, snapshot()[0])
    metrics, _ = resumed.update(rb, 1)  # update 6: the actor's
    assert not torch.equal(actor, snapshot()[0]) and {"sac/loss_actor", "sac/entropy"} <= set(metrics)


def test_policy_delay_needs_a_loss_with_separate_parts(builders):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = builders.resolve_config(compose("config", overrides=["optim.loss=lean_sac"]))
    actor, qvalue = builders.make_sac_agent(cfg, PointMazeEnv("zigzag"))
    loss, target = builders.make_loss(cfg, actor, qvalue)
    assert builders.policy_delay(cfg) == 1
    with pytest.raises(ValueError, match=r"policy_delay=2 needs a loss with qvalue_loss, actor_loss and alpha_loss"):
        SACUpdater(loss, builders.make_optimizer(cfg, loss), target, policy_delay=2)
    with pytest.raises(ValueError, match=r"policy_delay must be an int >= 1, got 0"):
        SACUpdater(loss, builders.make_optimizer(cfg, loss), target, policy_delay=0)
