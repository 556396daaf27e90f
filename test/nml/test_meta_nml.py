"""Tests of meta-NML: importance weighting, the exact fast adaptation path, batching, uncertainty, warm start."""

from __future__ import annotations

import copy
import math

import pytest
import torch
from torch import nn

from torchrl_mural.nml.meta_batch import MetaBatchSampler
from torchrl_mural.nml import MetaNML, MLEClassifier
from torchrl_mural.nml.adaptation import (
    func_adapted_logits,
    lowrank_adapted_logits,
    mlp_layers,
    weighted_cross_entropy,
)
from torchrl_mural.nml.kernels import kernel_weights, query_importance_weight


def _mlp(d: int, hidden: tuple[int, ...], dtype=torch.float32) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = d
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, 2))
    return nn.Sequential(*layers).to(dtype)


def _small(**kw) -> MetaNML:
    # raw inputs (the paper's network): the tests below check the adaptation arithmetic on it
    base = dict(
        hidden_sizes=(16, 16),
        num_pool_positives=32,
        num_pool_negatives=32,
        num_query_points=8,
        adaptation_batch_size=16,
        outer_batch_size=16,
        input_encoder=None,
    )
    base.update(kw)
    return MetaNML(2, **base)


# ----------------------------------------------------------------------------- importance weighting (A.2.1)
@pytest.mark.parametrize("n,b,k_query", [(100, 16, 1.0), (2048, 64, 1.0), (37, 37, 2.0), (50, 7, 0.5)])
def test_importance_weighting_identity(n, b, k_query):
    """One pass of minibatches, each with the down-weighted query, sums to the augmented full-dataset loss."""
    torch.manual_seed(0)
    net = _mlp(3, (8,), torch.float64)
    x, y = torch.randn(n, 3, dtype=torch.float64), torch.randint(0, 2, (n,)).double()
    xq, yq = torch.randn(1, 3, dtype=torch.float64), torch.ones(1, dtype=torch.float64)
    w_q = query_importance_weight(n, b, k_query)
    order = torch.randperm(n)
    total = 0.0
    for batch in order.split(b):  # ceil(n / b) minibatches, the last one possibly smaller
        bx, by = torch.cat([x[batch], xq]), torch.cat([y[batch], yq])
        bw = torch.cat([torch.ones(len(batch), dtype=torch.float64), torch.full((1,), w_q, dtype=torch.float64)])
        total = total + weighted_cross_entropy(net(bx), by, bw, normalize=False)
    full_w = torch.cat([torch.ones(n, dtype=torch.float64), torch.full((1,), k_query, dtype=torch.float64)])
    full = weighted_cross_entropy(net(torch.cat([x, xq])), torch.cat([y, yq]), full_w, normalize=False)
    torch.testing.assert_close(total, full, rtol=1e-12, atol=0)
    # The query appears ceil(n / b) times: without the rule the objective would be biased.
    assert math.ceil(n / b) * w_q == pytest.approx(k_query)


def test_sampler_pairs_both_labels_and_uses_the_weight_rule():
    torch.manual_seed(0)
    pos, neg = torch.randn(20, 2) + 2, torch.randn(40, 2)
    s = MetaBatchSampler(
        pos,
        neg,
        lambda_dist=0.5,
        k_query=2.0,
        num_query_points=6,
        num_pool_positives=50,
        num_pool_negatives=50,
        adaptation_batch_size=16,
        outer_batch_size=30,
        outer_sampling="uniform",
    )
    td = s.sample_tasks(s.query_pool)
    assert td.batch_size == torch.Size([6, 2])
    # Every point with BOTH labels (the authors' parity bug gave each point one label twice).
    torch.testing.assert_close(td["query_label"], torch.tensor([[0.0, 1.0]]).expand(6, 2))
    torch.testing.assert_close(td["query"][:, 0], td["query"][:, 1])
    # The query sits in both sets with its proposed label and the importance weight of the one rule.
    torch.testing.assert_close(td["adaptation_input"][..., 0, :], td["query"])
    torch.testing.assert_close(td["outer_label"][..., 0], td["query_label"])
    assert torch.all(td["adaptation_weight"][..., 0] == query_importance_weight(100, 16, 2.0))
    assert torch.all(td["outer_weight"][..., 0] == query_importance_weight(100, 30, 2.0))
    # Pool points carry the kernel weight to the query.
    k = kernel_weights(td["adaptation_input"][..., 1:, :], td["query"][..., None, :], 0.5)
    torch.testing.assert_close(td["adaptation_weight"][..., 1:], k)
    # Adaptation points are drawn without replacement (distinct pool of distinct points: balance=False).
    s2 = MetaBatchSampler(pos, neg, num_query_points=6, adaptation_batch_size=16, balance=False)
    ax = s2.sample_tasks(s2.query_pool)["adaptation_input"][..., 1:, :].reshape(-1, 15, 2)
    assert all(len(set(map(tuple, t.tolist()))) == 15 for t in ax)


def test_kernel_outer_sampling_keeps_the_exact_normaliser():
    torch.manual_seed(0)
    s = MetaBatchSampler(
        torch.randn(20, 2) + 1,
        torch.randn(40, 2),
        num_query_points=4,
        num_pool_positives=64,
        num_pool_negatives=64,
        outer_batch_size=8,
        outer_sampling="kernel",
    )
    td = s.sample_tasks(s.query_pool)
    full = kernel_weights(s.pool_inputs, td["query"][..., None, :], 0.5).sum(-1)
    torch.testing.assert_close(td["outer_weight"][..., 1:].sum(-1), full)
    assert torch.all(td["outer_weight"][..., 0] == query_importance_weight(128, 127, 1.0))  # the authors' k/2


def test_kernel_adaptation_sampling_is_an_unbiased_full_pool_estimate():
    torch.manual_seed(0)
    s = MetaBatchSampler(
        torch.randn(20, 2) + 1,
        torch.randn(40, 2),
        num_query_points=4,
        num_pool_positives=64,
        num_pool_negatives=64,
        adaptation_batch_size=9,
        adaptation_sampling="kernel",
    )
    td = s.sample_tasks(s.query_pool[:2].repeat(2000, 1))  # many draws for the same two queries
    k = kernel_weights(s.pool_inputs, td["query"][..., None, :], 0.5)  # [P, 2, N]
    w = td["adaptation_weight"]
    assert w.shape[-1] == 9 and torch.all(w[..., 0] == 1.0)  # the query at the full-pool weight k_query
    torch.testing.assert_close(w[..., 1:].sum(-1), k.sum(-1))  # the normaliser is exact, draw by draw
    # E[sum_j w_j y_j] = sum_i K_i y_i: the kernel-weighted share of goal examples around each query
    estimate = (w[..., 1:] * td["adaptation_label"][..., 1:]).sum(-1).reshape(2000, 2, 2).mean(0)
    exact = (k * s.pool_labels).sum(-1).reshape(2000, 2, 2)[0]
    torch.testing.assert_close(estimate, exact, rtol=0.05, atol=1e-3)
    with pytest.raises(ValueError, match="adaptation_sampling"):
        MetaBatchSampler(torch.randn(4, 2), torch.randn(4, 2), adaptation_sampling="x")


# ----------------------------------------------------------------------------- fast exact path == torch.func
@pytest.mark.parametrize("hidden", [(16,), (32, 24), (8, 8, 8)])
@pytest.mark.parametrize("d", [2, 7])
def test_lowrank_equals_func_on_random_data(hidden, d):
    torch.manual_seed(1)
    net = _mlp(d, hidden)
    t, m, e = 6, 9, 5
    ex, ax = torch.randn(t, e, d), torch.randn(t, m, d)
    ay, aw = torch.rand(t, m), torch.rand(t, m)  # soft labels: the single-direction identity still holds
    lr = 2.0  # large enough that the adapted logits really move
    fast = lowrank_adapted_logits(mlp_layers(net), ex, ax, ay, aw, inner_lr=lr)
    ref = func_adapted_logits(net, dict(net.named_parameters()), ex, ax, ay, aw, inner_lr=lr)
    assert (ref - net(ex)).abs().max() > 1e-2
    torch.testing.assert_close(fast, ref, atol=1e-5, rtol=1e-5)


def _assert_fast_path_equals_func_path(model: MetaNML, x: torch.Tensor) -> torch.Tensor:
    """Both query-time paths with the same random stream (same adaptation sets); returns the fast one."""
    torch.manual_seed(5)
    fast = model.nml_log_probs(x, method="lowrank")
    torch.manual_seed(5)
    ref = model.nml_log_probs(x, method="func")
    torch.testing.assert_close(fast, ref, atol=1e-5, rtol=1e-5)
    return fast


@pytest.mark.parametrize("mode", ["shared", "per_query", "full", "kernel", "none"])
def test_meta_nml_fast_path_equals_func_path(mode):
    torch.manual_seed(0)
    model = _small(inner_lr=0.5, adaptation_mode="per_query" if mode == "none" else mode)
    if mode != "none":
        model.set_context(torch.randn(10, 2) + 2, torch.randn(30, 2))
    x = torch.randn(13, 2) * 2
    _assert_fast_path_equals_func_path(model, x)


@pytest.mark.parametrize("mode", ["shared", "per_query", "full", "kernel"])
def test_encoded_inputs_fast_path_equals_func_path_and_kernel_stays_raw(mode):
    from torchrl_mural.modules import FourierFeatures

    torch.manual_seed(0)
    encoder = FourierFeatures(2, 8, sigma=1.0, seed=3)
    model = _small(inner_lr=0.5, adaptation_mode=mode, input_encoder=encoder)
    assert model.network[0].in_features == encoder.out_features
    model.fit(torch.randn(10, 2) + 2, torch.randn(30, 2), num_steps=3)
    x = torch.randn(13, 2) * 2
    fast = _assert_fast_path_equals_func_path(model, x)
    # the context holds raw inputs (the kernel of eq. 13 is on x), the encoding is a buffer of the state_dict
    assert model.context_inputs.shape[-1] == 2
    assert torch.equal(model.state_dict()["input_encoder.frequencies"], encoder.frequencies)
    twin = _small(inner_lr=0.5, adaptation_mode=mode, input_encoder=FourierFeatures(2, 8, sigma=1.0, seed=4))
    twin.load_state_dict(model.state_dict())
    torch.manual_seed(5)
    torch.testing.assert_close(twin.nml_log_probs(x, method="lowrank"), fast)


def test_trainable_input_encoder_is_refused():
    from torchrl_mural.modules import FourierFeatures

    with pytest.raises(ValueError, match="input_encoder must be fixed"):
        _small(input_encoder=FourierFeatures(2, 4, learnable=True))
    with pytest.raises(ValueError, match="out_features"):
        _small(input_encoder=nn.Identity())


@pytest.mark.parametrize("mode", ["full", "none"])
def test_batched_equals_per_query_loop(mode):
    torch.manual_seed(0)
    model = _small(inner_lr=0.3, adaptation_mode="full")
    if mode == "full":
        model.set_context(torch.randn(10, 2) + 2, torch.randn(30, 2))
    x = torch.randn(4, 3, 2)
    batched = model.p_success(x)
    loop = torch.stack([model.p_success(xi) for xi in x.reshape(-1, 2)]).reshape(4, 3)
    assert batched.shape == (4, 3)
    torch.testing.assert_close(batched, loop, atol=1e-6, rtol=1e-6)


@pytest.mark.parametrize("query_draw", ["fixed", "resample"])
def test_kernel_draw_estimates_the_full_step(query_draw):
    """adaptation_mode="kernel" is an unbiased estimate of the "full" step: at a small inner step the adapted
    log-probabilities are linear in the summed weighted gradients, so their mean over draws is the full step's.
    A fixed draw is redrawn with each context (here: the same pool set again), a resampled one with each call."""
    torch.manual_seed(0)
    model = _small(inner_lr=1e-3, adaptation_mode="full", query_draw=query_draw)
    model.set_context(torch.randn(10, 2) + 1, torch.randn(30, 2))
    pool = (model.context_inputs, model.context_labels)
    x = torch.randn(5, 2)
    base = torch.log_softmax(model.logits(x), dim=-1)
    full = model.nml_log_probs(x) - base
    model.adaptation_mode = "kernel"
    draws = []
    for _ in range(400):
        if query_draw == "fixed":
            model.use_fitted_pool(*pool)
        draws.append(model.nml_log_probs(x))
    kernel = torch.stack(draws).mean(0) - base
    assert full.abs().min() > 1e-5  # the step really moves the answer
    torch.testing.assert_close(kernel, full, rtol=0.05, atol=1e-6)


def test_kernel_draw_runs_in_bfloat16():
    """A bf16 copy of a kernel-mode model labels states (cdist has no half kernels: its distances go through
    float32) and agrees with the float32 model up to bf16 rounding under the same draw."""
    torch.manual_seed(0)
    model = _small(inner_lr=0.1, adaptation_mode="kernel")
    model.set_context(torch.randn(10, 2) + 1, torch.randn(30, 2))
    x = torch.randn(6, 2)
    low = copy.deepcopy(model).to(torch.bfloat16)
    with torch.no_grad():
        torch.manual_seed(5)
        ref = model.p_success(x)
        torch.manual_seed(5)
        out = low.p_success(x.to(torch.bfloat16))
    assert out.dtype == torch.bfloat16
    torch.testing.assert_close(out.float(), ref, atol=0.05, rtol=0.0)


def test_multi_step_func_path_one_step_matches_lowrank():
    torch.manual_seed(0)
    model = _small(inner_lr=0.3, adaptation_mode="full", adapt_steps=1)
    model.set_context(torch.randn(10, 2) + 2, torch.randn(30, 2))
    x = torch.randn(7, 2)
    one = model.p_success(x)
    model.adapt_steps = 3
    three = model.p_success(x)
    torch.testing.assert_close(model.nml_log_probs(x, method="func").shape, torch.Size([7, 2]))
    assert (one - three).abs().max() > 1e-4  # more steps move the answer
    with pytest.raises(ValueError, match="one SGD step"):
        model.nml_log_probs(x, method="lowrank")


@pytest.mark.parametrize("mode", ["per_query", "full", "kernel"])
def test_cached_context_statistics_follow_parameter_updates(mode):
    torch.manual_seed(0)
    model = _small(inner_lr=0.5, adaptation_mode=mode)
    model.set_context(torch.randn(10, 2) + 2, torch.randn(30, 2))
    x = torch.randn(6, 2)
    before = model.nml_log_probs(x)  # fills the cache
    with torch.no_grad():
        model.network[2].weight.mul_(1.5)  # an in-place update, as Adam does
    torch.manual_seed(3)
    fast = model.nml_log_probs(x)
    torch.manual_seed(3)
    ref = model.nml_log_probs(x, method="func")
    torch.testing.assert_close(fast, ref, atol=1e-5, rtol=1e-5)
    assert (fast - before).abs().max() > 1e-4
    model.double()  # a dtype change swaps the storage: the cache and the context follow
    assert model.nml_log_probs(x).dtype == torch.float64


# ----------------------------------------------------------------------------- behaviour
def test_far_query_is_uncertain_while_mle_is_confident():
    torch.manual_seed(0)
    pos = torch.randn(50, 2) * 0.3 + 1.0
    neg = torch.randn(200, 2) * 0.3 - 1.0
    model = MetaNML(
        2,
        hidden_sizes=(32, 32),
        num_pool_positives=128,
        num_pool_negatives=128,
        num_query_points=64,
        adaptation_batch_size=32,
        outer_batch_size=32,
        inner_lr=0.1,
        outer_lr=1e-2,
        queries_from="both",
    )
    model.fit(pos, neg, num_steps=150)
    far = torch.tensor([[4.0, -4.0], [-5.0, 5.0], [8.0, 8.0]])
    near = torch.tensor([[1.0, 1.0], [-1.0, -1.0]])
    p_far = model.p_success(far)
    assert (p_far - 0.5).abs().max() < 0.05
    p_near = model.p_success(near)
    assert p_near[0] > 0.8 and p_near[1] < 0.2  # it still classifies the data
    mle = MLEClassifier(2, hidden_sizes=(32, 32), lr=1e-2, weight_decay=0.0).fit(pos, neg, num_steps=300)
    with torch.no_grad():
        assert (mle.p_success(far) - 0.5).abs().max() > 0.3
    assert (model.p_mle(far) - 0.5).abs().max() > 0.3  # the unadapted meta-network is confident too


def test_before_fit_adapts_on_the_query_alone():
    torch.manual_seed(0)
    model = _small(inner_lr=0.5)
    x = torch.randn(5, 2)
    layers = mlp_layers(model.network)
    ex = x.repeat_interleave(2, 0)[:, None]
    y = torch.arange(2.0).repeat(5)[:, None]
    ref = lowrank_adapted_logits(layers, ex, ex, y, torch.ones(10, 1), inner_lr=0.5).log_softmax(-1)
    expected = ref[:, 0].gather(1, y.long()).reshape(5, 2)
    torch.testing.assert_close(model.nml_log_probs(x), expected.detach())


def test_fit_warm_starts_weights_and_adam_state():
    torch.manual_seed(0)
    model = _small()
    pos, neg = torch.randn(10, 2) + 2, torch.randn(30, 2)
    model.fit(pos, neg, num_steps=3)
    w = model.network[0].weight.detach().clone()
    state = model.optimizer.state[model.network[0].weight]
    assert int(state["step"]) == 3
    model.fit(pos, neg, num_steps=2)
    assert int(model.optimizer.state[model.network[0].weight]["step"]) == 5
    assert not torch.equal(w, model.network[0].weight)
    assert model.context_inputs.shape == (64, 2)  # the fitted pool became the context


def test_outputs_in_open_interval_and_shapes():
    torch.manual_seed(0)
    model = _small().fit(torch.randn(10, 2) + 2, torch.randn(30, 2), num_steps=2)
    for mode in ("shared", "per_query", "full", "kernel"):
        model.adaptation_mode = mode
        p = model.p_success(torch.randn(2, 3, 2))
        assert p.shape == (2, 3) and bool(((p > 0) & (p < 1)).all())
    assert model.p_mle(torch.randn(4, 2)).shape == (4,)
    assert model.logits(torch.randn(4, 2)).shape == (4, 2)
    assert model(torch.randn(3, 2)).shape == (3,)


@pytest.mark.parametrize(
    "kwargs,name",
    [
        ({"lambda_dist": 0.0}, "lambda_dist"),
        ({"inner_lr": -1.0}, "inner_lr"),
        ({"outer_lr": 0.0}, "outer_lr"),
        ({"k_query": float("nan")}, "k_query"),
        ({"adapt_steps": 0}, "adapt_steps"),
        ({"tasks_per_step": 3}, "tasks_per_step"),
        ({"adaptation_mode": "x"}, "adaptation_mode"),
        ({"adaptation_batch_size": 0}, "adaptation_batch_size"),
    ],
)
def test_constructor_errors_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        _small(**kwargs)


def test_input_errors_name_the_argument():
    model = _small()
    with pytest.raises(ValueError, match="x must have shape"):
        model.p_success(torch.randn(3, 5))
    with pytest.raises(ValueError, match="non-finite"):
        model.p_success(torch.tensor([[0.0, float("nan")]]))
    with pytest.raises(ValueError, match="positives"):
        model.fit(torch.empty(0, 2), torch.randn(4, 2), num_steps=1)
    with pytest.raises(ValueError, match="negatives"):
        model.set_context(torch.randn(3, 2), torch.randn(4, 3))
    with pytest.raises(ValueError, match="num_steps"):
        model.fit(torch.randn(3, 2), torch.randn(4, 2), num_steps=0)


@pytest.mark.slow
def test_more_test_time_steps_approach_naive_cnml():
    """Appendix Fig. 11/12: meta-NML after 1, 2, 5, 10 steps approaches naive CNML on the same dataset."""
    from torchrl_mural.nml import NaiveCNML

    torch.manual_seed(0)
    pos = (torch.randn(10, 2) * 0.3 + 1.0).double()
    neg = (torch.randn(30, 2) * 0.5 - 0.5).double()
    # lambda_dist huge -> every kernel weight is 1 and the "full" adaptation objective is exactly the augmented
    # CNML objective (sum_i CE_i + CE_q) / (N + 1) that NaiveCNML minimises.
    model = MetaNML(
        2,
        hidden_sizes=(16, 16),
        lambda_dist=1e4,
        inner_lr=0.5,
        outer_lr=1e-2,
        num_pool_positives=10,
        num_pool_negatives=30,
        num_query_points=16,
        adaptation_batch_size=41,
        outer_batch_size=40,
        outer_sampling="uniform",
        adaptation_mode="full",
        queries_from="both",
        input_encoder=None,
    ).double()
    model.fit(pos, neg, num_steps=200)
    model.set_context(pos, neg, balance=False)
    q = torch.rand(20, 2).double() * 4 - 2
    naive = NaiveCNML(model.network, 2, steps_per_query=1000, lr=1e-2, optimizer="adam", tol=1e-6).fit(pos, neg)
    p_naive = naive.p_success(q)
    gaps = []
    for steps in (1, 2, 5, 10):
        model.adapt_steps = steps
        gaps.append((model.p_success(q) - p_naive).abs().mean().item())
    assert all(a > b for a, b in zip(gaps, gaps[1:])), gaps


if __name__ == "__main__":
    pytest.main([__file__, "-q"])


def test_default_classifier_ranks_goal_over_novel_over_visited():
    # The issue-18 set: 2048 visited states in x in [-4, -1], 150 goal examples at (3, 3). With queries from the
    # visited states only (the authors' maze setting) the goal scored no higher than unexplored space (0.35 vs 0.36).
    torch.manual_seed(0)
    visited = torch.rand(2048, 2) * torch.tensor([3.0, 8.0]) + torch.tensor([-4.0, -4.0])
    goal = torch.randn(150, 2) * 0.2 + 3.0
    novel = torch.rand(256, 2) * torch.tensor([2.0, 6.0]) + torch.tensor([0.0, -4.0])  # unexplored, away from the goal
    model = MetaNML(2, hidden_sizes=(128, 128)).fit(goal, visited, num_steps=160)
    torch.manual_seed(1)
    p = {
        name: float(model.p_success(x).mean())
        for name, x in (("goal", goal), ("novel", novel), ("visited", visited[torch.randperm(2048)[:256]]))
    }
    assert p["goal"] >= 0.9, p
    assert 0.3 <= p["novel"] <= 0.7, p
    assert p["visited"] <= 0.1, p


@pytest.mark.parametrize("mode", ["kernel", "shared", "per_query", "full"])
def test_fixed_draw_is_a_function_of_the_state(mode):
    """query_draw="fixed" (the default): between two fits a state gets the same p in every call and in any batch
    (shuffled, split, alone), in every adaptation mode; "resample" draws anew per call (the subset modes differ)."""
    torch.manual_seed(0)
    model = _small(adaptation_mode=mode).fit(torch.randn(10, 2) + 2, torch.randn(40, 2), num_steps=2)
    x = torch.randn(300, 2) * 2
    p = model.p_success(x)
    perm = torch.randperm(300)
    torch.testing.assert_close(model.p_success(x), p, atol=1e-6, rtol=0)
    torch.testing.assert_close(model.p_success(x[perm]), p[perm], atol=1e-6, rtol=0)
    torch.testing.assert_close(torch.cat([model.p_success(x[:7]), model.p_success(x[7:])]), p, atol=1e-6, rtol=0)
    torch.testing.assert_close(model.p_success(x[5:6]), p[5:6], atol=1e-6, rtol=0)
    model.fit(torch.randn(10, 2) + 2, torch.randn(40, 2), num_steps=1)  # a new fit, a new draw
    assert model.p_success(x).ne(p).any()
    if mode != "full":
        model.query_draw = "resample"
        assert (model.p_success(x) - model.p_success(x)).abs().max() > 1e-4


def test_fixed_draw_survives_a_state_dict_round_trip():
    torch.manual_seed(0)
    model = _small().fit(torch.randn(10, 2) + 2, torch.randn(40, 2), num_steps=2)
    copy = _small()
    copy.load_state_dict(model.state_dict())
    x = torch.randn(50, 2)
    torch.testing.assert_close(copy.p_success(x), model.p_success(x), atol=1e-6, rtol=0)


def test_fit_rejects_one_positive_and_too_few_negatives():
    model = _small()
    with pytest.raises(ValueError, match=r"at least 2 success examples, got positives of shape \(1, 2\)"):
        model.fit(torch.randn(1, 2), torch.randn(40, 2), num_steps=1)
    with pytest.raises(ValueError, match=r"got 5 negatives, fewer than adaptation_batch_size=16"):
        model.fit(torch.randn(10, 2), torch.randn(5, 2), num_steps=1)
