"""Adapted predictions of meta-NML: the network after SGD step(s) on a kernel-weighted adaptation set.

Two implementations of the same function, ``θ' = θ − α ∇θ L_in(θ)`` followed by ``f_θ'(x_eval)``:

* :func:`func_adapted_logits`, the reference: ``torch.func`` (``functional_call`` + ``grad`` + ``vmap`` over tasks),
  for any number of SGD steps and any network ``functional_call`` accepts.
* :func:`lowrank_adapted_logits` / :func:`adapted_forward`, the fast EXACT path for one SGD step on an MLP
  (``Linear -> ReLU -> ... -> Linear(·, 2)``). The gradient of layer ``l`` is a sum of per-point outer products,
  ``G_l = Σ_j β_j u_{l,j} a_{l-1,j}^T``, so the adapted pre-activation at an evaluation point is

      z'_l = W_l a'_{l-1} + b_l − α Σ_j β_j u_{l,j} (a_{l-1,j} · a'_{l-1} + 1),

  with ``a`` the layer inputs and ``u`` the "unit backprop" at the adaptation points, both under θ. No per-task
  parameters are ever materialised; a task costs its evaluation forward plus small ``m × H`` products.

Why one direction suffices for the 2-logit softmax head: with a soft target ``t = [1 − y, y]`` the cross-entropy
gradient w.r.t. the logits is ``softmax(z) − t = (p₁ − y)·[−1, 1]`` (both vectors sum to one), so every point
back-propagates along the single output direction ``e = [−1, 1]``: ``u`` is the backprop of the logit difference
``z₁ − z₀`` and ``β_j = c_j (p₁(x_j) − y_j)``, with ``c_j = w_j / Σ_k w_k`` the normalised weights. This is exact,
not an approximation. Autograd through :func:`lowrank_adapted_logits` gives exact second-order MAML gradients;
``first_order=True`` detaches the adaptation statistics (the gradient), as first-order MAML does.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn
from torch.func import functional_call, grad, vmap

__all__ = [
    "AdaptationTerm",
    "PointStats",
    "adapted_forward",
    "func_adapted_logits",
    "mlp_layers",
    "lowrank_adapted_logits",
    "point_stats",
    "weighted_cross_entropy",
]

Layers = Sequence[tuple[torch.Tensor, torch.Tensor]]


def weighted_cross_entropy(
    logits: torch.Tensor, labels: torch.Tensor, weights: torch.Tensor, *, normalize: bool = True
) -> torch.Tensor:
    """Weighted cross-entropy of 2-logit predictions against soft targets ``[1 − y, y]``, reduced over points.

    This is the authors' weighted loss: ``Σ_i w_i CE_i / Σ_i w_i`` (``normalize=True``), or the plain weighted sum.

    Args:
        logits (Tensor): ``[..., n, 2]`` logits over {fail, success}.
        labels (Tensor): ``[..., n]`` success labels in [0, 1] (soft labels allowed).
        weights (Tensor): ``[..., n]`` non-negative weights.

    Keyword Args:
        normalize (bool, optional): divide by the weight sum. Defaults to ``True``.

    Returns:
        Tensor of shape ``[...]``.

    Examples:
        >>> logits = torch.zeros(3, 2)
        >>> weighted_cross_entropy(logits, torch.tensor([0.0, 1.0, 1.0]), torch.ones(3))
        tensor(0.6931)
    """
    logp = F.log_softmax(logits, dim=-1)
    ce = -(1.0 - labels) * logp[..., 0] - labels * logp[..., 1]
    total = (weights * ce).sum(-1)
    return total / weights.sum(-1) if normalize else total


def mlp_layers(
    network: nn.Module, params: Mapping[str, torch.Tensor] | None = None
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """The ``(weight, bias)`` pairs of an MLP ``Sequential(Linear, ReLU, ..., Linear(·, 2))``, for the fast path.

    Args:
        network (nn.Module): an ``nn.Sequential`` alternating ``nn.Linear`` and ``nn.ReLU``, ending in a 2-output
            ``nn.Linear``.
        params (Mapping[str, Tensor], optional): replacement parameters keyed like ``network.named_parameters()``
            (e.g. inside ``torch.func.grad``). Defaults to the network's own parameters.

    Raises:
        ValueError: naming ``network`` if it is not such an MLP (the low-rank identity needs exactly this structure).

    Examples:
        >>> net = nn.Sequential(nn.Linear(2, 8), nn.ReLU(), nn.Linear(8, 2))
        >>> [w.shape for w, _ in mlp_layers(net)]
        [torch.Size([8, 2]), torch.Size([2, 8])]
    """
    if not isinstance(network, nn.Sequential) or len(network) == 0:
        raise ValueError(
            f"network must be an nn.Sequential MLP (Linear, ReLU, ..., Linear), got {type(network).__name__}."
        )
    mods = list(network)
    ok = all(isinstance(m, nn.Linear) and m.bias is not None for m in mods[0::2]) and all(
        isinstance(m, nn.ReLU) for m in mods[1::2]
    )
    if not ok or len(mods) % 2 == 0 or mods[-1].out_features != 2:
        raise ValueError(
            "network must alternate nn.Linear (with bias) and nn.ReLU and end in nn.Linear(·, 2) (two logits); "
            f"got {network}."
        )
    if params is None:
        return [(m.weight, m.bias) for m in mods[0::2]]
    return [(params[f"{i}.weight"], params[f"{i}.bias"]) for i in range(0, len(mods), 2)]


@dataclass
class PointStats:
    """What the one-step gradient needs from a set of points under θ.

    Attributes:
        inputs (list[Tensor]): per layer, its input activation ``a_{l-1}``, shape ``[..., m, H_{l-1}]``.
        units (list[Tensor]): per hidden layer, ``u_l = ∂(z₁ − z₀)/∂z_l``, shape ``[..., m, H_l]`` (the output layer's
            is the constant ``[−1, 1]`` and is not stored).
        p (Tensor): ``[..., m]`` success probability ``softmax(f_θ(x))[1]``.
    """

    inputs: list[torch.Tensor]
    units: list[torch.Tensor]
    p: torch.Tensor

    def index(self, idx: torch.Tensor, workspace: dict | None = None) -> PointStats:
        """Rows ``idx`` along the point dimension of unbatched stats (``[N, H]`` -> ``idx.shape + [H]``).

        ``workspace`` (a dict kept by the caller across calls of equal or smaller size) holds the output buffers:
        the gathered blocks are tens of MB, and a fresh one per query chunk costs more in page faults than the copy
        itself (per-query and kernel draws at (512, 512): ~2.5x faster labelling with the buffers reused).
        """
        flat = idx.reshape(-1)
        tensors = [*self.inputs, *self.units, self.p]
        out = []
        for i, t in enumerate(tensors):
            shape = (len(flat), *t.shape[1:])
            buffer = None if workspace is None else workspace.get(i)
            if (
                buffer is None
                or buffer.shape[0] < len(flat)
                or buffer.shape[1:] != shape[1:]
                or buffer.dtype != t.dtype
            ):
                buffer = t.new_empty(shape)
                if workspace is not None:
                    workspace[i] = buffer
            rows = torch.index_select(t, 0, flat, out=buffer[: len(flat)])
            out.append(rows.view(*idx.shape, *t.shape[1:]))
        n = len(self.inputs)
        return PointStats(out[:n], out[n:-1], out[-1])

    def unsqueeze(self, dim: int) -> PointStats:
        return PointStats(
            [a.unsqueeze(dim) for a in self.inputs], [u.unsqueeze(dim) for u in self.units], self.p.unsqueeze(dim)
        )

    def detach(self) -> PointStats:
        return PointStats([a.detach() for a in self.inputs], [u.detach() for u in self.units], self.p.detach())


def point_stats(layers: Layers, x: torch.Tensor) -> PointStats:
    """Forward pass plus the backprop of the logit difference, by hand (differentiable w.r.t. the layers).

    Args:
        layers: ``(weight, bias)`` pairs from :func:`mlp_layers`.
        x (Tensor): ``[..., m, d]`` points.

    Examples:
        >>> net = nn.Sequential(nn.Linear(2, 8), nn.ReLU(), nn.Linear(8, 2))
        >>> s = point_stats(mlp_layers(net), torch.randn(5, 2))
        >>> [a.shape[-1] for a in s.inputs], [u.shape[-1] for u in s.units], s.p.shape
        ([2, 8], [8], torch.Size([5]))
    """
    inputs = []
    a = x
    n = len(layers)
    for i, (w, b) in enumerate(layers):
        inputs.append(a)
        z = F.linear(a, w, b)
        if i < n - 1:
            a = torch.relu(z)
    p = torch.sigmoid(z[..., 1] - z[..., 0])
    units: list[torch.Tensor] = []
    if n > 1:
        # threshold_backward(g, a, 0) = g * (a > 0): the fused ReLU backward (a = relu(z) > 0 iff z > 0), and
        # differentiable, so autograd through it gives the second-order MAML terms.
        w_last = layers[-1][0]
        g = _relu_backward((w_last[1] - w_last[0]).expand_as(inputs[-1]), inputs[-1])  # ∂(z₁ − z₀)/∂z_{n-2}
        for i in range(n - 2, -1, -1):
            units.insert(0, g)
            if i > 0:
                g = _relu_backward(g @ layers[i][0], inputs[i])
    return PointStats(inputs, units, p)


def _relu_backward(grad_out: torch.Tensor, relu_out: torch.Tensor) -> torch.Tensor:
    return torch.ops.aten.threshold_backward(grad_out, relu_out, 0)


@dataclass
class AdaptationTerm:
    """A group of adaptation points and their gradient coefficients for :func:`adapted_forward`.

    Attributes:
        stats (PointStats): statistics with batch shape ``[T | 1, m]`` (a leading 1 is shared by all tasks).
        beta (Tensor): ``β = c (p − y)`` broadcastable to ``[T, E, m]``, e.g. ``[T, 1, m]`` when every evaluation
            point of a task shares it, or ``[T, E, 1]`` for one point whose label differs per evaluation row.
    """

    stats: PointStats
    beta: torch.Tensor

    def detach(self) -> AdaptationTerm:
        return AdaptationTerm(self.stats.detach(), self.beta.detach())


def _coef(a: torch.Tensor, inputs: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """``(a · a_j + 1) β_j`` for every evaluation row and adaptation point: ``[T, E, m]``."""
    if inputs.shape[0] == 1 and a.ndim == 3:  # shared points: one large 2-D matmul is much faster on CPU
        k = (a.reshape(-1, a.shape[-1]) @ inputs[0].mT).reshape(*a.shape[:-1], inputs.shape[-2])
    elif inputs.shape[-2] == 1 and a.ndim == 3:  # a single point per task (the query itself)
        k = torch.bmm(a, inputs.mT)
    else:
        k = a @ inputs.mT
    return (k + 1.0) * beta


def _sub_correction(z: torch.Tensor, coef: torch.Tensor, units: torch.Tensor, inner_lr: float) -> torch.Tensor:
    """``z − α coef @ units`` as one fused op (``addmm`` / ``baddbmm`` / ``addcmul``).

    Without autograd (query time) the update is in place: fresh multi-MB buffers cost page faults on CPU.
    """
    inplace = not torch.is_grad_enabled()
    if units.shape[0] == 1 and z.ndim == 3:
        flat, c2 = z.view(-1, z.shape[-1]), coef.reshape(-1, coef.shape[-1])
        if inplace:
            flat.addmm_(c2, units[0], alpha=-inner_lr)
            return z
        return torch.addmm(flat, c2, units[0], alpha=-inner_lr).view(z.shape)
    if units.shape[-2] == 1:  # rank-1 update per task: [T, E, 1] x [T, 1, H]
        return z.addcmul_(coef, units, value=-inner_lr) if inplace else torch.addcmul(z, coef, units, value=-inner_lr)
    if z.ndim == 3:
        return z.baddbmm_(coef, units, alpha=-inner_lr) if inplace else torch.baddbmm(z, coef, units, alpha=-inner_lr)
    return z - inner_lr * (coef @ units)


def adapted_forward(
    layers: Layers, eval_x: torch.Tensor, terms: Sequence[AdaptationTerm], inner_lr: float
) -> torch.Tensor:
    """Logits of the network after one SGD step (step size ``inner_lr``), evaluated at ``eval_x``, exactly.

    Args:
        layers: ``(weight, bias)`` pairs of θ.
        eval_x (Tensor): ``[T, E, d]`` evaluation points of ``T`` tasks.
        terms (Sequence[AdaptationTerm]): the adaptation points of the step; their gradient contributions add up.
        inner_lr (float): the SGD step size α.

    Returns:
        Tensor ``[T, E, 2]``: ``f_θ'(eval_x)`` with ``θ' = θ − α Σ_terms Σ_j β_j ∇θ (z₁ − z₀)(x_j)``.

    Examples:
        >>> net = nn.Sequential(nn.Linear(2, 8), nn.ReLU(), nn.Linear(8, 2))
        >>> stats = point_stats(mlp_layers(net), torch.randn(1, 4, 2))
        >>> term = AdaptationTerm(stats, torch.full((3, 1, 4), 0.1))
        >>> adapted_forward(mlp_layers(net), torch.randn(3, 5, 2), [term], 0.01).shape
        torch.Size([3, 5, 2])
    """
    a = eval_x
    n = len(layers)
    for i, (w, b) in enumerate(layers):
        z = F.linear(a, w, b)
        for t in terms:
            coef = _coef(a, t.stats.inputs[i], t.beta)  # [T, E, m]
            if i < n - 1:
                z = _sub_correction(z, coef, t.stats.units[i], inner_lr)
            else:
                s = coef.sum(-1, keepdim=True)  # output direction e = [-1, 1]
                z = z + inner_lr * torch.cat([s, -s], dim=-1)
        if i < n - 1:
            a = torch.relu(z) if torch.is_grad_enabled() else z.relu_()
        else:
            a = z
    return a


def lowrank_adapted_logits(
    layers: Layers,
    eval_x: torch.Tensor,
    adapt_x: torch.Tensor,
    adapt_y: torch.Tensor,
    adapt_w: torch.Tensor,
    *,
    inner_lr: float,
    first_order: bool = False,
) -> torch.Tensor:
    """Fast exact one-step adaptation on explicit per-task adaptation sets (the meta-training path).

    Each task ``t`` takes one SGD step on ``weighted_cross_entropy(f(adapt_x[t]), adapt_y[t], adapt_w[t])`` and
    is evaluated at ``eval_x[t]``. Equal to :func:`func_adapted_logits` with ``steps=1`` (tested to 1e-5).

    Args:
        layers: ``(weight, bias)`` pairs of θ (from :func:`mlp_layers`).
        eval_x (Tensor): ``[T, E, d]``.
        adapt_x (Tensor): ``[T, m, d]``.
        adapt_y (Tensor): ``[T, m]`` labels in [0, 1].
        adapt_w (Tensor): ``[T, m]`` unnormalised weights (normalised by their sum here).

    Keyword Args:
        inner_lr (float): SGD step size α.
        first_order (bool, optional): detach the inner gradient (first-order MAML). Defaults to ``False``.

    Examples:
        >>> net = nn.Sequential(nn.Linear(2, 8), nn.ReLU(), nn.Linear(8, 2))
        >>> out = lowrank_adapted_logits(mlp_layers(net), torch.randn(3, 5, 2), torch.randn(3, 4, 2),
        ...                              torch.ones(3, 4), torch.ones(3, 4), inner_lr=0.1)
        >>> out.shape
        torch.Size([3, 5, 2])
    """
    stats = point_stats(layers, adapt_x)
    beta = adapt_w / adapt_w.sum(-1, keepdim=True) * (stats.p - adapt_y)
    term = AdaptationTerm(stats, beta.unsqueeze(-2))
    if first_order:
        term = term.detach()
    return adapted_forward(layers, eval_x, [term], inner_lr)


def func_adapted_logits(
    network: nn.Module,
    params: Mapping[str, torch.Tensor],
    eval_x: torch.Tensor,
    adapt_x: torch.Tensor,
    adapt_y: torch.Tensor,
    adapt_w: torch.Tensor,
    *,
    inner_lr: float,
    steps: int = 1,
    chunk_size: int | None = None,
) -> torch.Tensor:
    """Reference adaptation with ``torch.func``: ``steps`` SGD steps per task, vmapped over tasks.

    Every step uses the same adaptation set (the full-batch gradient of the task's weighted loss); second-order
    terms are kept, so this function can itself be differentiated (``torch.func.grad`` over ``params``).

    Args:
        network (nn.Module): any module ``functional_call`` accepts, mapping ``[n, d]`` to ``[n, 2]`` logits.
        params (Mapping[str, Tensor]): θ, keyed like ``network.named_parameters()``.
        eval_x (Tensor): ``[T, E, d]``; adapt_x ``[T, m, d]``; adapt_y, adapt_w ``[T, m]``.

    Keyword Args:
        inner_lr (float): SGD step size α.
        steps (int, optional): number of SGD steps. Defaults to ``1``.
        chunk_size (int, optional): ``vmap`` chunk size (bounds memory). Defaults to all tasks at once.

    Examples:
        >>> net = nn.Sequential(nn.Linear(2, 8), nn.ReLU(), nn.Linear(8, 2))
        >>> out = func_adapted_logits(net, dict(net.named_parameters()), torch.randn(3, 5, 2), torch.randn(3, 4, 2),
        ...                           torch.ones(3, 4), torch.ones(3, 4), inner_lr=0.1, steps=2)
        >>> out.shape
        torch.Size([3, 5, 2])
    """

    def inner_loss(p, ax, ay, aw):
        return weighted_cross_entropy(functional_call(network, p, (ax,)), ay, aw)

    def task(ax, ay, aw, ex):
        p = dict(params)
        for _ in range(steps):
            g = grad(inner_loss)(p, ax, ay, aw)
            p = {k: p[k] - inner_lr * g[k] for k in p}
        return functional_call(network, p, (ex,))

    return vmap(task, chunk_size=chunk_size)(adapt_x, adapt_y, adapt_w, eval_x)
