"""LeanSACLoss computes TorchRL's SACLoss: the same losses and gradients on the same batch and parameters."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict

from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.objectives import LeanSACLoss

CONF = Path(__file__).resolve().parents[2] / "conf"


def _script_loss(builders, encoding: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=["optim.loss=sac", f"network.encoding={encoding}"])
    torch.manual_seed(0)
    env = PointMazeEnv("zigzag", batch_size=[4])
    actor, qvalue = builders.make_sac_agent(cfg, env)
    sac, _ = builders.make_loss(cfg, actor, qvalue)
    with torch.no_grad():  # targets that differ from the online critics, as after some training
        for key, p in sac.target_qvalue_network_params.flatten_keys().items():
            if key.endswith(("weight", "bias")):  # the encoder's fixed frequencies stay the online ones
                p.add_(0.05 * torch.randn_like(p))
    return sac, cfg.optim.gamma


def _batch(n: int = 64) -> TensorDict:
    g = torch.Generator().manual_seed(3)
    return TensorDict(
        {
            "observation": torch.rand(n, 2, generator=g) * 8 - 4,
            "action": torch.rand(n, 2, generator=g) * 2 - 1,
            "next": {
                "observation": torch.rand(n, 2, generator=g) * 8 - 4,
                "reward": torch.rand(n, 1, generator=g),
                "terminated": torch.rand(n, 1, generator=g) < 0.2,
                "done": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        [n],
    )


def _losses_and_grads(loss_fn, params: dict, batch: TensorDict, seed: int) -> tuple[dict, dict]:
    for p in params.values():
        p.grad = None
    torch.manual_seed(seed)
    out = loss_fn(batch.clone())
    (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
    values = {k: out[k].detach().clone() for k in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")}
    return values, {k: p.grad.detach().clone() for k, p in params.items()}


@pytest.mark.parametrize("encoding", ["fourier", "none"])
def test_lean_sac_equals_sac_loss(builders, encoding):
    sac, gamma = _script_loss(builders, encoding)
    lean = LeanSACLoss.from_sac(sac, gamma=gamma)
    batch = _batch()
    sac_params = {
        **{f"actor.{k}": v for k, v in sac.actor_network_params.flatten_keys().items() if v.requires_grad},
        **{f"q.{k}": v for k, v in sac.qvalue_network_params.flatten_keys().items() if v.requires_grad},
        "log_alpha": sac.log_alpha,
    }
    ours, sac_grads = _losses_and_grads(sac, sac_params, batch, seed=7)
    lean_params = {
        **{f"actor.{k}": v for k, v in lean.actor_network.named_parameters()},
        **{f"q.w{i}": w for i, w in enumerate(lean.qvalue.weights)},
        **{f"q.b{i}": b for i, b in enumerate(lean.qvalue.biases)},
        "log_alpha": lean.log_alpha,
    }
    theirs, lean_grads = _losses_and_grads(lean, lean_params, batch, seed=7)
    for key in ours:
        torch.testing.assert_close(theirs[key], ours[key], rtol=1e-5, atol=1e-6, msg=key)
    # the actor's gradients, parameter by parameter (the same modules, in the same order)
    sac_actor = [g for k, g in sac_grads.items() if k.startswith("actor.")]
    lean_actor = [g for k, g in lean_grads.items() if k.startswith("actor.")]
    assert len(sac_actor) == len(lean_actor) > 0
    for a, b in zip(sac_actor, lean_actor):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)
    # the critics': SACLoss's [N, out, in] weights against the stacked [N, in, out]
    sac_w = [g for k, g in sac_grads.items() if k.startswith("q.") and k.endswith("weight")]
    sac_b = [g for k, g in sac_grads.items() if k.startswith("q.") and k.endswith("bias")]
    for i, (gw, gb) in enumerate(zip(sac_w, sac_b)):
        torch.testing.assert_close(lean_grads[f"q.w{i}"], gw.transpose(-1, -2), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(lean_grads[f"q.b{i}"][:, 0], gb, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(lean_grads["log_alpha"], sac_grads["log_alpha"], rtol=1e-5, atol=1e-7)


def test_update_targets_is_the_soft_update(builders):
    from torchrl.objectives import SoftUpdate

    sac, gamma = _script_loss(builders, "fourier")
    updater = SoftUpdate(sac, tau=0.005)  # its construction copies the online critics into the targets
    lean = LeanSACLoss.from_sac(sac, gamma=gamma)
    with torch.no_grad():
        for key, p in sac.qvalue_network_params.flatten_keys().items():
            if key.endswith(("weight", "bias")):
                p.add_(0.1)
        lean.load_sac_critics(sac)  # online moved, targets as before
    updater.step()
    lean.update_targets(0.005)
    expected = LeanSACLoss.from_sac(sac, gamma=gamma)
    for ours, theirs in zip(lean._targets()[0] + lean._targets()[1], expected._targets()[0] + expected._targets()[1]):
        torch.testing.assert_close(ours, theirs, rtol=1e-6, atol=1e-7)


def _script_pair(builders, loss: str):
    """The script's actor, critic, loss and target updater for ``optim.loss=<loss>``, from one seed."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=["preset=cpu", f"optim.loss={loss}"])
    torch.manual_seed(0)
    actor, qvalue = builders.make_sac_agent(cfg, PointMazeEnv("zigzag", batch_size=[4]))
    loss_module, target_updater = builders.make_loss(cfg, actor, qvalue)
    return cfg, loss_module, target_updater, torch.random.get_rng_state()


def test_lean_sac_trains_as_sac_loss_to_the_bit(builders):
    """Built by the script from the same seed, LeanSACLoss draws SACLoss's ensemble (members apart, the generator
    left in the same state) and every update gives the same numbers: swapping the loss changes no run."""
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from torchrl_mural.training import SACUpdater

    cfg, sac, sac_targets, sac_rng = _script_pair(builders, "sac")
    _, lean, lean_targets, lean_rng = _script_pair(builders, "lean_sac")
    assert torch.equal(sac_rng, lean_rng)

    def critics(params) -> list[torch.Tensor]:
        flat = params.flatten_keys()
        return [flat[k].transpose(-1, -2) for k in flat.keys() if k.endswith("weight")]

    for ours, theirs in zip(lean.qvalue.weights, critics(sac.qvalue_network_params)):
        assert torch.equal(ours, theirs)
    assert not torch.equal(lean.qvalue.weights[0][0], lean.qvalue.weights[0][1])  # two critics, not one twice
    data = _batch(2000)
    metrics = {}
    for name, loss, targets in (("sac", sac, sac_targets), ("lean", lean, lean_targets)):
        rb = TensorDictReplayBuffer(storage=LazyTensorStorage(2000), batch_size=256)
        rb.extend(data)
        torch.manual_seed(11)
        metrics[name], _ = SACUpdater(loss, builders.make_optimizer(cfg, loss), targets).update(rb, 20)
    assert metrics["lean"] == metrics["sac"]
    for ours, theirs in zip(lean.qvalue.weights, critics(sac.qvalue_network_params)):
        assert torch.equal(ours, theirs)
    for ours, theirs in zip(lean._targets()[0], critics(sac.target_qvalue_network_params)):
        assert torch.equal(ours, theirs)


def test_twin_critics_replay_the_lean_runs_made_before_the_fix(builders):
    """optim.lean_twin_critics=true: both members start as the critic's copies (and so stay identical), as in the
    LeanSACLoss runs committed before the fix; the generator is left as the critic's construction left it."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=["preset=cpu", "optim.loss=lean_sac", "optim.lean_twin_critics=true"])
    torch.manual_seed(0)
    actor, qvalue = builders.make_sac_agent(cfg, PointMazeEnv("zigzag", batch_size=[4]))
    before = torch.random.get_rng_state()
    lean, _ = builders.make_loss(cfg, actor, qvalue)
    assert torch.equal(torch.random.get_rng_state(), before)
    for w in lean.qvalue.weights:
        assert torch.equal(w[0], w[1])
