"""Tests of MetaNMLLoss: keys, outputs, exact second-order (and first-order) MAML gradients."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torch.func import functional_call, grad, vmap

from torchrl_mural.nml.meta_batch import MetaBatchSampler
from torchrl_mural.nml.adaptation import func_adapted_logits, weighted_cross_entropy
from torchrl_mural.objectives import MetaNMLLoss


def _net(dtype=torch.float32) -> nn.Sequential:
    return nn.Sequential(nn.Linear(2, 12), nn.ReLU(), nn.Linear(12, 10), nn.ReLU(), nn.Linear(10, 2)).to(dtype)


def _batch(dtype=torch.float32, points: int = 5) -> TensorDict:
    torch.manual_seed(0)
    s = MetaBatchSampler(
        torch.randn(20, 2) + 1.5,
        torch.randn(40, 2),
        num_query_points=8,
        num_pool_positives=32,
        num_pool_negatives=32,
        adaptation_batch_size=12,
        outer_batch_size=10,
    )
    return s.sample(points).to(dtype)


def _reference_meta_loss(net, params, td, inner_lr):
    """The MAML meta-loss written with torch.func only: adapted params per task, outer loss, mean."""
    d = td["query"].shape[-1]
    ax = td["adaptation_input"].reshape(-1, td["adaptation_input"].shape[-2], d)
    ox = td["outer_input"].reshape(-1, td["outer_input"].shape[-2], d)
    logits = func_adapted_logits(
        net,
        params,
        ox,
        ax,
        td["adaptation_label"].reshape(len(ax), -1),
        td["adaptation_weight"].reshape(len(ax), -1),
        inner_lr=inner_lr,
    )
    return weighted_cross_entropy(
        logits, td["outer_label"].reshape(len(ox), -1), td["outer_weight"].reshape(len(ox), -1)
    ).mean()


def test_outputs_and_backward():
    net = _net()
    loss = MetaNMLLoss(net, inner_lr=1.0)
    out = loss(_batch())
    assert set(out.keys()) == {"loss_meta_nml", "pre_adaptation_query_likelihood", "post_adaptation_query_likelihood"}
    assert out.batch_size == torch.Size([])
    out["loss_meta_nml"].backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())
    assert not out["post_adaptation_query_likelihood"].requires_grad
    # Adapting towards the proposed label raises that label's likelihood at the query.
    assert out["post_adaptation_query_likelihood"] > out["pre_adaptation_query_likelihood"]


def test_second_order_gradient_matches_torch_func():
    net = _net(torch.float64)
    td = _batch(torch.float64)
    lr = 0.7
    loss = MetaNMLLoss(net, inner_lr=lr)
    assert loss.method == "lowrank"
    out = loss(td)["loss_meta_nml"]
    fast = torch.autograd.grad(out, list(net.parameters()))
    params = {k: v.detach() for k, v in net.named_parameters()}
    ref_loss = _reference_meta_loss(net, params, td, lr)
    ref = grad(lambda p: _reference_meta_loss(net, p, td, lr))(params)
    torch.testing.assert_close(out, ref_loss, rtol=1e-10, atol=1e-12)
    for (name, _), g in zip(net.named_parameters(), fast):
        torch.testing.assert_close(g, ref[name], rtol=1e-8, atol=1e-10)
    # The second-order terms are really there: first-order gradients differ.
    fo = torch.autograd.grad(
        MetaNMLLoss(net, inner_lr=lr, first_order=True)(td)["loss_meta_nml"], list(net.parameters())
    )
    assert max((a - b).abs().max() for a, b in zip(fast, fo)) > 1e-6


def test_first_order_gradient_is_the_outer_gradient_at_the_adapted_params():
    net = _net(torch.float64)
    td = _batch(torch.float64)
    lr = 0.7
    fo = torch.autograd.grad(
        MetaNMLLoss(net, inner_lr=lr, first_order=True)(td)["loss_meta_nml"], list(net.parameters())
    )
    params = {k: v.detach() for k, v in net.named_parameters()}
    d = 2
    ax = td["adaptation_input"].reshape(-1, 12, d)
    ay, aw = td["adaptation_label"].reshape(len(ax), -1), td["adaptation_weight"].reshape(len(ax), -1)
    ox = td["outer_input"].reshape(-1, 11, d)
    oy, ow = td["outer_label"].reshape(len(ox), -1), td["outer_weight"].reshape(len(ox), -1)

    def inner(p, x, y, w):
        return weighted_cross_entropy(functional_call(net, p, (x,)), y, w)

    def task_grad(x, y, w, xo, yo, wo):
        g = grad(inner)(params, x, y, w)
        adapted = {k: params[k] - lr * g[k] for k in params}
        return grad(inner)(adapted, xo, yo, wo)

    per_task = vmap(task_grad)(ax, ay, aw, ox, oy, ow)
    for (name, _), g in zip(net.named_parameters(), fo):
        torch.testing.assert_close(g, per_task[name].mean(0), rtol=1e-8, atol=1e-10)


def test_func_method_and_multi_step():
    net = _net(torch.float64)
    td = _batch(torch.float64)
    a = MetaNMLLoss(net, inner_lr=0.5, method="func")(td)["loss_meta_nml"]
    b = MetaNMLLoss(net, inner_lr=0.5)(td)["loss_meta_nml"]
    torch.testing.assert_close(a, b)
    two = MetaNMLLoss(net, inner_lr=0.5, adapt_steps=2)
    assert two.method == "func"
    two(td)["loss_meta_nml"].backward()


def test_set_keys_round_trip_and_unknown_key():
    loss = MetaNMLLoss(_net())
    assert loss.tensor_keys.query == "query"
    loss.set_keys(query=("meta", "q"), outer_weight="ow")
    assert loss.tensor_keys.query == ("meta", "q") and loss.tensor_keys.outer_weight == "ow"
    assert ("meta", "q") in loss.in_keys and "ow" in loss.in_keys
    td = _batch()
    td["meta", "q"] = td.pop("query")
    td["ow"] = td.pop("outer_weight")
    assert torch.isfinite(loss(td)["loss_meta_nml"])
    loss.set_keys(query=None)
    assert loss.tensor_keys.query == "query"
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(not_a_key="x")


def test_input_errors():
    loss = MetaNMLLoss(_net())
    td = _batch()
    with pytest.raises(KeyError, match="outer_label"):
        loss(td.exclude("outer_label"))
    bad = td.clone()
    bad.batch_size = []
    bad["adaptation_weight"] = bad["adaptation_weight"][..., :-1]
    with pytest.raises(ValueError, match="adaptation_weight"):
        loss(bad)
    with pytest.raises(ValueError, match="inner_lr"):
        MetaNMLLoss(_net(), inner_lr=0.0)
    with pytest.raises(ValueError, match="adapt_steps"):
        MetaNMLLoss(_net(), adapt_steps=0)
    with pytest.raises(ValueError, match="network"):
        MetaNMLLoss(nn.Sequential(nn.Linear(2, 3)), method="lowrank")


if __name__ == "__main__":
    pytest.main([__file__, "-q"])
