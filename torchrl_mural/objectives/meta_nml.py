"""The MAML meta-loss of meta-NML (appendix A.2, eq. 12 with the kernel-weighted losses of A.2.2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule

from torchrl_mural.nml.base import check_fixed_encoder, check_positive
from torchrl_mural.nml.meta_training import adaptation_method, flatten_tasks, meta_loss_terms

__all__ = ["MetaNMLLoss"]


class MetaNMLLoss(LossModule):
    """Meta-NML meta-loss: the kernel-weighted outer loss of each (query, proposed label) task after adaptation.

    For each task ``τ = (x_q, y)`` the network θ takes ``adapt_steps`` SGD steps (step size ``inner_lr``) on the
    normalised weighted cross-entropy of its adaptation set, ``θ' = θ − α ∇θ Σ_j w_j CE_j / Σ_j w_j``, and the loss
    is the normalised weighted cross-entropy of its outer set under θ', averaged over tasks (Li et al., 2021,
    https://arxiv.org/abs/2107.07184, appendix A.2). The meta-batch carries the query inside both sets (the
    sampler :class:`~torchrl_mural.nml.meta_batch.MetaBatchSampler` puts it at index 0 with its importance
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
        >>> from torchrl_mural.nml.meta_batch import MetaBatchSampler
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
        if reduction not in ("mean", "sum"):
            raise ValueError(f"reduction must be 'mean' or 'sum', got {reduction!r}.")
        method = adaptation_method(network, method, adapt_steps, first_order)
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
        self._get(tensordict, "query_label")
        ax, ox = self._get(tensordict, "adaptation_input"), self._get(tensordict, "outer_input")
        for name, t in (("adaptation_input", ax), ("outer_input", ox)):
            if t.shape[:-2] != lead or t.shape[-1] != d:
                raise ValueError(
                    f"{name} (key {getattr(k, name)!r}) must have shape {tuple(lead)} + [n, {d}], got {tuple(t.shape)}."
                )
        for prefix, x in (("adaptation", ax), ("outer", ox)):
            y = self._get(tensordict, f"{prefix}_label")
            w = self._get(tensordict, f"{prefix}_weight")
            if y.shape != x.shape[:-1] or w.shape != x.shape[:-1]:
                raise ValueError(
                    f"{prefix}_label and {prefix}_weight must have shape {tuple(x.shape[:-1])}, "
                    f"got {tuple(y.shape)} and {tuple(w.shape)}."
                )
        keys = {name: getattr(k, name) for name in self._AcceptedKeys.__dataclass_fields__}
        loss, pre, post = meta_loss_terms(
            self.network,
            *flatten_tasks(tensordict, keys),
            inner_lr=self.inner_lr,
            adapt_steps=self.adapt_steps,
            first_order=self.first_order,
            method=self.method,
            input_encoder=self.input_encoder,
            reduction=self.reduction,
        )
        return TensorDict(
            {"loss_meta_nml": loss, "pre_adaptation_query_likelihood": pre, "post_adaptation_query_likelihood": post},
            batch_size=[],
        )
