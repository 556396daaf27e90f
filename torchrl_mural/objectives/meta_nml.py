"""The MAML meta-loss of meta-NML (appendix A.2, eq. 12 with the kernel-weighted losses of A.2.2)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule

from torchrl_mural.nml.adaptation import (
    func_adapted_logits,
    lowrank_adapted_logits,
    mlp_layers,
    weighted_cross_entropy,
)
from torchrl_mural.data.meta_batch import MetaBatchSampler
from torchrl_mural.nml.base import check_fixed_encoder, check_int, check_labelled_sets, check_positive
from torchrl_mural.nml.meta_nml import MetaNML

__all__ = ["MetaNMLLoss", "meta_train"]


class MetaNMLLoss(LossModule):
    """Meta-NML meta-loss: the kernel-weighted outer loss of each (query, proposed label) task after adaptation.

    For each task ``τ = (x_q, y)`` the network θ takes ``adapt_steps`` SGD steps (step size ``inner_lr``) on the
    normalised weighted cross-entropy of its adaptation set, ``θ' = θ − α ∇θ Σ_j w_j CE_j / Σ_j w_j``, and the loss
    is the normalised weighted cross-entropy of its outer set under θ', averaged over tasks (Li et al., 2021,
    https://arxiv.org/abs/2107.07184, appendix A.2). The meta-batch carries the query inside both sets (the
    sampler :class:`~torchrl_mural.data.meta_batch.MetaBatchSampler` puts it at index 0 with its importance
    weight), so this loss needs no knowledge of the weighting rule.

    Gradients are exact second-order MAML by default (as in the authors' meta-training); ``first_order=True``
    drops the second-order terms. One step on an MLP uses the exact low-rank path
    (:func:`~torchrl_mural.nml.adaptation.lowrank_adapted_logits`), otherwise ``torch.func``.

    Args:
        network (nn.Module): the classifier, ``[n, d] -> [n, 2]`` logits over {fail, success}.

    Keyword Args:
        inner_lr (float, optional): inner SGD step size α. Defaults to ``0.01``.
        adapt_steps (int, optional): inner SGD steps. Defaults to ``1``.
        first_order (bool, optional): first-order MAML. Only with the low-rank path (one step on an MLP).
            Defaults to ``False``.
        method (str, optional): ``"auto"``, ``"lowrank"`` or ``"func"``. Defaults to ``"auto"``.
        reduction (str, optional): ``"mean"`` or ``"sum"`` over tasks. Defaults to ``"mean"``.
        input_encoder (nn.Module, optional): a fixed encoding (no trainable parameters, e.g. random Fourier
            features) applied to every input before ``network``; the meta-batch's kernel weights stay those of the
            raw inputs. Defaults to ``None``.

    Examples:
        >>> from torchrl_mural.data.meta_batch import MetaBatchSampler
        >>> net = nn.Sequential(nn.Linear(2, 16), nn.ReLU(), nn.Linear(16, 2))
        >>> sampler = MetaBatchSampler(torch.randn(10, 2) + 2, torch.randn(30, 2), num_query_points=4,
        ...                            num_pool_positives=16, num_pool_negatives=16, adaptation_batch_size=8)
        >>> loss = MetaNMLLoss(net, inner_lr=0.01)
        >>> out = loss(sampler.sample(4))
        >>> out["loss_meta_nml"].backward()
        >>> sorted(out.keys())
        ['loss_meta_nml', 'post_adaptation_query_likelihood', 'pre_adaptation_query_likelihood']
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys of the meta-batch (set with :meth:`set_keys`).

        Attributes:
            query (NestedKey): query points ``[*B, d]``. Defaults to ``"query"``.
            query_label (NestedKey): proposed labels ``[*B]``. Defaults to ``"query_label"``.
            adaptation_input (NestedKey): ``[*B, b, d]``. Defaults to ``"adaptation_input"``.
            adaptation_label (NestedKey): ``[*B, b]``. Defaults to ``"adaptation_label"``.
            adaptation_weight (NestedKey): unnormalised ``[*B, b]``. Defaults to ``"adaptation_weight"``.
            outer_input (NestedKey): ``[*B, n, d]``. Defaults to ``"outer_input"``.
            outer_label (NestedKey): ``[*B, n]``. Defaults to ``"outer_label"``.
            outer_weight (NestedKey): unnormalised ``[*B, n]``. Defaults to ``"outer_weight"``.
        """

        query: NestedKey = "query"
        query_label: NestedKey = "query_label"
        adaptation_input: NestedKey = "adaptation_input"
        adaptation_label: NestedKey = "adaptation_label"
        adaptation_weight: NestedKey = "adaptation_weight"
        outer_input: NestedKey = "outer_input"
        outer_label: NestedKey = "outer_label"
        outer_weight: NestedKey = "outer_weight"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    network: nn.Module
    out_keys = ["loss_meta_nml", "pre_adaptation_query_likelihood", "post_adaptation_query_likelihood"]

    def __init__(
        self,
        network: nn.Module,
        *,
        inner_lr: float = 0.01,
        adapt_steps: int = 1,
        first_order: bool = False,
        method: Literal["auto", "lowrank", "func"] = "auto",
        reduction: Literal["mean", "sum"] = "mean",
        input_encoder: nn.Module | None = None,
    ) -> None:
        super().__init__()
        self.network = network
        self.input_encoder = check_fixed_encoder(input_encoder)
        self.inner_lr = check_positive("inner_lr", inner_lr)
        if isinstance(adapt_steps, bool) or not isinstance(adapt_steps, int) or adapt_steps < 1:
            raise ValueError(f"adapt_steps must be an integer >= 1, got {adapt_steps!r}.")
        self.adapt_steps = adapt_steps
        if method not in ("auto", "lowrank", "func"):
            raise ValueError(f"method must be 'auto', 'lowrank' or 'func', got {method!r}.")
        if reduction not in ("mean", "sum"):
            raise ValueError(f"reduction must be 'mean' or 'sum', got {reduction!r}.")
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
        self.method = method
        self.first_order = first_order
        self.reduction = reduction
        self._in_keys = None

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._in_keys = None  # no value estimator; only the in_keys depend on the keys

    def _set_in_keys(self) -> None:
        self._in_keys = [getattr(self.tensor_keys, f) for f in self._AcceptedKeys.__dataclass_fields__]

    @property
    def in_keys(self):
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    @in_keys.setter
    def in_keys(self, values):
        self._in_keys = values

    def _get(self, td: TensorDictBase, name: str) -> torch.Tensor:
        key = getattr(self.tensor_keys, name)
        value = td.get(key, None)
        if value is None:
            raise KeyError(
                f"MetaNMLLoss expects the key {key!r} ({name}) in the meta-batch, got keys {list(td.keys(True))}."
            )
        return value

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Meta-loss of a meta-batch of tasks (any batch shape): ``loss_meta_nml`` plus detached diagnostics."""
        k = self.tensor_keys
        q = self._get(tensordict, "query")
        d = q.shape[-1]
        lead = q.shape[:-1]
        qx = q.reshape(-1, d)
        qy = self._get(tensordict, "query_label").reshape(-1).to(qx.dtype)
        ax, ox = self._get(tensordict, "adaptation_input"), self._get(tensordict, "outer_input")
        for name, t in (("adaptation_input", ax), ("outer_input", ox)):
            if t.shape[:-2] != lead or t.shape[-1] != d:
                raise ValueError(
                    f"{name} (key {getattr(k, name)!r}) must have shape {tuple(lead)} + [n, {d}], got {tuple(t.shape)}."
                )
        sets = {}
        for prefix, x in (("adaptation", ax), ("outer", ox)):
            y = self._get(tensordict, f"{prefix}_label")
            w = self._get(tensordict, f"{prefix}_weight")
            if y.shape != x.shape[:-1] or w.shape != x.shape[:-1]:
                raise ValueError(
                    f"{prefix}_label and {prefix}_weight must have shape {tuple(x.shape[:-1])}, "
                    f"got {tuple(y.shape)} and {tuple(w.shape)}."
                )
            n = x.shape[-2]
            sets[prefix] = (x.reshape(-1, n, d), y.reshape(-1, n).to(qx.dtype), w.reshape(-1, n).to(qx.dtype))
        (ax, ay, aw), (ox, oy, ow) = sets["adaptation"], sets["outer"]

        # Evaluate the adapted network on the outer set and, for the diagnostic, on the query itself. The sampler's
        # kernel weights were computed on the raw inputs; only the network sees the encoded ones.
        eval_x = torch.cat([ox, qx[:, None]], dim=1)
        if self.input_encoder is not None:
            eval_x, ax, qx = self.input_encoder(eval_x), self.input_encoder(ax), self.input_encoder(qx)
        if self.method == "lowrank":
            logits = lowrank_adapted_logits(
                mlp_layers(self.network), eval_x, ax, ay, aw, inner_lr=self.inner_lr, first_order=self.first_order
            )
        else:
            params = dict(self.network.named_parameters())
            logits = func_adapted_logits(
                self.network, params, eval_x, ax, ay, aw, inner_lr=self.inner_lr, steps=self.adapt_steps
            )
        outer = weighted_cross_entropy(logits[:, :-1], oy, ow)
        loss = outer.mean() if self.reduction == "mean" else outer.sum()

        with torch.no_grad():
            def likelihood(lg: torch.Tensor) -> torch.Tensor:
                p1 = F.softmax(lg, dim=-1)[..., 1]
                return (qy * p1 + (1 - qy) * (1 - p1)).mean()

            pre = likelihood(self.network(qx))
            post = likelihood(logits[:, -1].detach())
        return TensorDict(
            {"loss_meta_nml": loss, "pre_adaptation_query_likelihood": pre, "post_adaptation_query_likelihood": post},
            batch_size=[],
        )


def _wrapping_meta_batches(sampler: MetaBatchSampler, tasks_per_step: int):
    """Meta-batches of successive meta-epochs (passes over the shuffled query pool), without end."""
    while True:
        yielded = False
        for batch in sampler.meta_epoch(tasks_per_step):
            yielded = True
            yield batch
        if not yielded:
            raise RuntimeError("the meta-batch sampler produced an empty meta-epoch.")


def meta_train(model: MetaNML, positives: torch.Tensor, negatives: torch.Tensor, *, num_steps: int) -> MetaNML:
    """Meta-train ``model`` for ``num_steps`` Adam updates on tasks from ``positives`` and ``negatives`` (the loop
    behind :meth:`MetaNML.fit <torchrl_mural.nml.MetaNML.fit>`, which documents the schedule); warm start.

    A fresh :class:`~torchrl_mural.data.meta_batch.MetaBatchSampler` draws the pool and query pool with the
    model's settings, :class:`MetaNMLLoss` scores each meta-batch, the model's own Adam (kept on the model so
    that its ``state_dict`` is complete) steps, and the pool becomes the model's context.

    Examples:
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
    loss_fn = MetaNMLLoss(
        model.network,
        inner_lr=model.inner_lr,
        adapt_steps=model.adapt_steps,
        first_order=model.first_order,
        input_encoder=model.input_encoder,
    )
    # The sampler and its meta-epoch iterator live for this call only: a generator kept on the model made a
    # fitted model impossible to pickle or deep-copy (ParallelEnv workers, launchers that pickle a job).
    batches = _wrapping_meta_batches(sampler, model.tasks_per_step)
    for _ in range(num_steps):
        batch = next(batches)
        model.optimizer.zero_grad(set_to_none=True)
        loss_fn(batch)["loss_meta_nml"].backward()
        model.optimizer.step()
    return model.use_fitted_pool(sampler.pool_inputs, sampler.pool_labels)


MetaNML.use_meta_trainer(meta_train)
