"""Meta-training of meta-NML (appendix A.2, eq. 12 with the kernel-weighted losses of A.2.2): the loss of a
meta-batch and the loop behind :meth:`MetaNML.fit <torchrl_mural.nml.MetaNML.fit>`.

The TorchRL face of the loss is :class:`~torchrl_mural.objectives.MetaNMLLoss` (configurable keys); it and the loop
share :func:`meta_loss_terms`, so the model trains itself with ``torchrl_mural.nml`` alone.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Literal

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import nn

from torchrl_mural.nml.adaptation import func_adapted_logits, lowrank_adapted_logits, mlp_layers, weighted_cross_entropy
from torchrl_mural.nml.base import check_int, check_labelled_sets
from torchrl_mural.nml.meta_batch import MetaBatchSampler

__all__ = ["adaptation_method", "flatten_tasks", "meta_loss_terms", "meta_train"]


def adaptation_method(
    network: nn.Module, method: Literal["auto", "lowrank", "func"], adapt_steps: int, first_order: bool
) -> Literal["lowrank", "func"]:
    """The inner-step implementation: the exact low-rank path for one step on an MLP, else ``torch.func``
    (``"auto"``); ``first_order`` needs the low-rank path."""
    if method not in ("auto", "lowrank", "func"):
        raise ValueError(f"method must be 'auto', 'lowrank' or 'func', got {method!r}.")
    if method == "lowrank" or (method == "auto" and adapt_steps == 1):
        if adapt_steps != 1:
            raise ValueError(f"method='lowrank' is exact for one SGD step only, got adapt_steps={adapt_steps}.")
        try:
            mlp_layers(network)
            method = "lowrank"
        except ValueError:
            if method == "lowrank":
                raise
            method = "func"
    elif method == "auto":
        method = "func"
    if first_order and method != "lowrank":
        raise ValueError("first_order=True needs the low-rank path (adapt_steps=1 on an MLP).")
    return method


def meta_loss_terms(
    network: nn.Module,
    query: torch.Tensor,
    query_label: torch.Tensor,
    adaptation: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    outer: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    *,
    inner_lr: float,
    adapt_steps: int,
    first_order: bool,
    method: Literal["lowrank", "func"],
    input_encoder: nn.Module | None = None,
    reduction: Literal["mean", "sum"] = "mean",
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The meta-loss of ``T`` tasks and its two diagnostics (query likelihood before and after adaptation).

    Args:
        network (nn.Module): ``[n, d'] -> [n, 2]`` logits (after ``input_encoder`` when given).
        query (Tensor): ``[T, d]``; query_label ``[T]``.
        adaptation (tuple): inputs ``[T, b, d]``, labels ``[T, b]``, unnormalised weights ``[T, b]``.
        outer (tuple): the same for the outer sets, ``[T, n, ...]``.

    Returns:
        ``(loss, pre_adaptation_query_likelihood, post_adaptation_query_likelihood)``.
    """
    (ax, ay, aw), (ox, oy, ow) = adaptation, outer
    qx, qy = query, query_label
    # The adapted network is evaluated on the outer set and, for the diagnostic, on the query itself. The
    # sampler's kernel weights were computed on the raw inputs; only the network sees the encoded ones.
    eval_x = torch.cat([ox, qx[:, None]], dim=1)
    if input_encoder is not None:
        eval_x, ax, qx = input_encoder(eval_x), input_encoder(ax), input_encoder(qx)
    if method == "lowrank":
        logits = lowrank_adapted_logits(
            mlp_layers(network), eval_x, ax, ay, aw, inner_lr=inner_lr, first_order=first_order
        )
    else:
        params = dict(network.named_parameters())
        logits = func_adapted_logits(network, params, eval_x, ax, ay, aw, inner_lr=inner_lr, steps=adapt_steps)
    per_task = weighted_cross_entropy(logits[:, :-1], oy, ow)
    loss = per_task.mean() if reduction == "mean" else per_task.sum()
    with torch.no_grad():

        def likelihood(lg: torch.Tensor) -> torch.Tensor:
            p1 = F.softmax(lg, dim=-1)[..., 1]
            return (qy * p1 + (1 - qy) * (1 - p1)).mean()

        pre = likelihood(network(qx))
        post = likelihood(logits[:, -1].detach())
    return loss, pre, post


def flatten_tasks(batch: TensorDictBase, keys=None) -> tuple:
    """A meta-batch of any batch shape as :func:`meta_loss_terms`'s ``query, query_label, adaptation, outer``
    (tasks flattened to one dim). ``keys`` maps the eight entry names (``"query"``, ``"adaptation_input"``, ...) to
    the batch's keys; ``None`` reads them by name (the sampler's)."""

    def get(name):
        return batch.get(name if keys is None else keys[name])

    q = get("query")
    d = q.shape[-1]
    qx = q.reshape(-1, d)
    qy = get("query_label").reshape(-1).to(qx.dtype)
    sets = []
    for prefix in ("adaptation", "outer"):
        x = get(f"{prefix}_input")
        n = x.shape[-2]
        y, w = get(f"{prefix}_label"), get(f"{prefix}_weight")
        sets.append((x.reshape(-1, n, d), y.reshape(-1, n).to(qx.dtype), w.reshape(-1, n).to(qx.dtype)))
    return qx, qy, sets[0], sets[1]


def _wrapping_meta_batches(sampler: MetaBatchSampler, tasks_per_step: int) -> Iterator[TensorDictBase]:
    """Meta-batches of successive meta-epochs (passes over the shuffled query pool), without end."""
    while True:
        yielded = False
        for batch in sampler.meta_epoch(tasks_per_step):
            yielded = True
            yield batch
        if not yielded:
            raise RuntimeError("the meta-batch sampler produced an empty meta-epoch.")


def meta_train(model: nn.Module, positives: torch.Tensor, negatives: torch.Tensor, *, num_steps: int) -> nn.Module:
    """Meta-train a :class:`~torchrl_mural.nml.MetaNML` ``model`` for ``num_steps`` Adam updates on tasks from
    ``positives`` and ``negatives`` (the loop behind ``MetaNML.fit``, which documents the schedule); warm start.

    A fresh :class:`~torchrl_mural.nml.meta_batch.MetaBatchSampler` draws the pool and query pool with the model's
    settings, :func:`meta_loss_terms` scores each meta-batch, the model's own Adam (kept on the model so that its
    ``state_dict`` is complete) steps, and the pool becomes the model's context.

    Examples:
        >>> from torchrl_mural.nml import MetaNML
        >>> model = MetaNML(2, hidden_sizes=(16,), num_pool_positives=16, num_pool_negatives=16, num_query_points=4,
        ...                 adaptation_batch_size=8, outer_batch_size=8, tasks_per_step=2)
        >>> meta_train(model, torch.randn(10, 2) + 3, torch.randn(30, 2), num_steps=2).context_inputs.shape
        torch.Size([32, 2])
    """
    positives, negatives = check_labelled_sets(positives, negatives, model.in_features, model.param_device)
    check_int("num_steps", num_steps)
    dtype = model.param_dtype
    sampler = MetaBatchSampler(
        positives.to(dtype),
        negatives.to(dtype),
        lambda_dist=model.lambda_dist,
        k_query=model.k_query,
        num_query_points=model.num_query_points,
        num_pool_positives=model.num_pool_positives,
        num_pool_negatives=model.num_pool_negatives,
        adaptation_batch_size=model.adaptation_batch_size,
        outer_batch_size=model.outer_batch_size,
        outer_sampling=model.outer_sampling,
        adaptation_sampling="kernel" if model.adaptation_mode == "kernel" else "uniform",
        queries_from=model.queries_from,
    )
    method = adaptation_method(model.network, "auto", model.adapt_steps, model.first_order)
    # The sampler and its meta-epoch iterator live for this call only: a generator kept on the model made a
    # fitted model impossible to pickle or deep-copy (launchers that pickle a job).
    batches = _wrapping_meta_batches(sampler, model.tasks_per_step)
    for _ in range(num_steps):
        batch = next(batches)
        model.optimizer.zero_grad(set_to_none=True)
        loss, _, _ = meta_loss_terms(
            model.network,
            *flatten_tasks(batch),
            inner_lr=model.inner_lr,
            adapt_steps=model.adapt_steps,
            first_order=model.first_order,
            method=method,
            input_encoder=model.input_encoder,
        )
        loss.backward()
        model.optimizer.step()
    return model.use_fitted_pool(sampler.pool_inputs, sampler.pool_labels)
