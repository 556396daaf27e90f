"""Naive CNML: the definition by brute force, one full training run per query and label, batched with torch.func."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch.func import functional_call, grad, vmap

from torchrl_mural.nml.base import SuccessClassifier, check_features, check_labelled_sets, check_positive

__all__ = ["NaiveCNML", "TabularLogisticModel"]

_OPTIMIZERS = ("gd", "adam")


class TabularLogisticModel(nn.Module):
    """A logistic model with one free logit per discrete state, read through one-hot inputs.

    ``forward(x)`` maps one-hot rows ``[..., num_states]`` to one logit ``[..., 1]``. Its maximum-likelihood solution
    is the per-state empirical frequency, so :class:`NaiveCNML` over it must reproduce Theorem 1 — the test that ties
    the brute-force definition to :class:`~torchrl_mural.nml.TabularCNML`.

    Examples:
        >>> model = TabularLogisticModel(3)
        >>> model(torch.eye(3)).shape
        torch.Size([3, 1])
    """

    def __init__(self, num_states: int) -> None:
        super().__init__()
        if isinstance(num_states, bool) or int(num_states) != num_states or num_states < 1:
            raise ValueError(f"num_states must be a positive integer, got {num_states!r}.")
        self.num_states = int(num_states)
        # Zero logits: p = 1/2 everywhere before training, the natural uninformed initialisation.
        self.logits = nn.Parameter(torch.zeros(self.num_states))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x @ self.logits).unsqueeze(-1)


class NaiveCNML(SuccessClassifier):
    """Conditional NML by its definition: retrain on ``D ∪ {(x, y)}`` for every query ``x`` and label ``y``.

    For each query and each label ``y ∈ {0, 1}`` the model is trained, from its *current* parameters (the given
    initialisation — e.g. an MLE fit, or a fresh network), on the augmented objective

        L_y(θ) = (Σ_i CE(f_θ(x_i), y_i) + k_query · CE(f_θ(x), y)) / (N + k_query),

    i.e. the weighted mean over the augmented dataset (normalised by the weight sum, as the authors' weighted losses;
    ``k_query = 1`` is plain CNML). Then ``p(1|x) = p_θ1(1|x) / (p_θ1(1|x) + p_θ0(0|x))``.

    All ``2 Q`` training runs (queries × labels) advance together: per-task parameters are stacked and one
    ``vmap(grad(.))`` over ``functional_call`` gives every gradient of a step, so there is no Python loop over
    queries — only over optimisation steps. A task stops (its parameters freeze) once the norm of its full gradient is
    at most ``tol``, so each query's answer does not depend on which other queries share the call. The loop ends when
    every task has converged or after ``steps_per_query`` steps. This is the slow reference that meta-NML approximates
    (naive CNML at (2048, 2048) costs seconds to a minute per query on CPU, see ``cpu-perf.md`` §3); use it on toy
    problems. Memory grows as ``2 Q × (number of parameters + N × activations)``.

    The model maps ``[..., d]`` to two logits (softmax over {0, 1}, as the meta-NML MLP) or one logit (sigmoid).

    Args:
        model (nn.Module): the classifier; its parameters at query time are the initialisation (not modified).
        in_features (int): input dimension ``d``.
        steps_per_query (int): maximal number of optimisation steps per task.
        lr (float): step size.
        optimizer (str): ``"adam"`` (per-task Adam, default betas) or ``"gd"`` (full-batch gradient descent).
        tol (float): a task has converged when its gradient norm is ``<= tol``; 0 runs all ``steps_per_query``.
        k_query (float): weight of the query point in the augmented objective.

    Examples:
        >>> model = TabularLogisticModel(3)
        >>> cnml = NaiveCNML(model, 3, steps_per_query=3000, lr=0.05).fit(torch.eye(3)[[2]], torch.eye(3)[[0, 0, 2]])
        >>> cnml.p_success(torch.eye(3)).round(decimals=3)  # Theorem 1: 1/4, 1/2, 2/4
        tensor([0.2500, 0.5000, 0.5000])
    """

    def __init__(
        self,
        model: nn.Module,
        in_features: int,
        *,
        steps_per_query: int = 500,
        lr: float = 1e-2,
        optimizer: str = "adam",
        tol: float = 1e-6,
        k_query: float = 1.0,
    ) -> None:
        super().__init__()
        if not isinstance(model, nn.Module):
            raise TypeError(f"model must be an nn.Module, got {type(model).__name__}.")
        if isinstance(in_features, bool) or int(in_features) != in_features or in_features < 1:
            raise ValueError(f"in_features must be a positive integer, got {in_features!r}.")
        if isinstance(steps_per_query, bool) or int(steps_per_query) != steps_per_query or steps_per_query < 1:
            raise ValueError(f"steps_per_query must be a positive integer, got {steps_per_query!r}.")
        check_positive("lr", lr)
        check_positive("k_query", k_query)
        if optimizer not in _OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {_OPTIMIZERS}, got {optimizer!r}.")
        if not isinstance(tol, (int, float)) or isinstance(tol, bool) or not tol >= 0 or tol == float("inf"):
            raise ValueError(f"tol must be a finite number >= 0, got {tol!r}.")
        self.model = model
        self.in_features = int(in_features)
        self.steps_per_query = int(steps_per_query)
        self.lr = float(lr)
        self.optimizer = optimizer
        self.tol = float(tol)
        self.k_query = float(k_query)
        self.register_buffer("data_x", torch.empty(0, self.in_features))
        self.register_buffer("data_y", torch.empty(0))
        #: Number of steps the last call ran (all tasks converged earlier if below ``steps_per_query``).
        self.last_query_steps = 0

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        # The dataset buffers change size with every fit: take the saved sizes before copying into them.
        for name in ("data_x", "data_y"):
            saved = state_dict.get(prefix + name)
            if isinstance(saved, torch.Tensor):
                setattr(self, name, torch.empty_like(saved, device=getattr(self, name).device))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    # ------------------------------------------------------------------------------------------------ model access
    def _log_probs(self, params: dict, buffers: dict, x: torch.Tensor) -> torch.Tensor:
        """``[log p(0|x), log p(1|x)]`` stacked last, for one- or two-logit models."""
        out = functional_call(self.model, (params, buffers), (x,))
        if out.shape[-1] == 2:
            return F.log_softmax(out, dim=-1)
        z = out[..., 0]
        return torch.stack([F.logsigmoid(-z), F.logsigmoid(z)], dim=-1)

    def fit(self, positives: torch.Tensor, negatives: torch.Tensor) -> NaiveCNML:
        """Store the dataset ``D``: ``positives`` (label 1) and ``negatives`` (label 0), each ``[N, d]``.

        Nothing is trained here: every query trains from the model's parameters at query time.
        """
        positives, negatives = check_labelled_sets(positives, negatives, self.in_features, self.param_device)
        dtype = next(self.model.parameters()).dtype
        with torch.no_grad():
            out = self.model(positives[:1].to(dtype))
        if out.shape[-1] not in (1, 2) or out.shape[:-1] != (1,):
            raise ValueError(
                f"model must map [..., {self.in_features}] to [..., 1] or [..., 2] logits, got output shape "
                f"{tuple(out.shape)} for an input of shape (1, {self.in_features})."
            )
        self.data_x = torch.cat([positives, negatives]).to(dtype)
        self.data_y = torch.cat([torch.ones(len(positives)), torch.zeros(len(negatives))]).to(dtype)
        return self

    # ---------------------------------------------------------------------------------------------------- queries
    def label_log_likelihoods(self, x: torch.Tensor) -> torch.Tensor:
        """``[log p_θ0(0|x), log p_θ1(1|x)]`` after training on each augmented dataset, shape ``[..., 2]``."""
        # Before any fit D is empty and each task trains on the query alone: CNML's answer for a model that has seen
        # no data (the training script labels its first collected states before the first fit).
        x = check_features(x, self.in_features, "x", self.param_device)
        lead = x.shape[:-1]
        dtype = self.data_x.dtype
        xq = x.reshape(-1, self.in_features).to(dtype)
        num_tasks = 2 * xq.shape[0]
        # Task t = (query t // 2, label t % 2).
        task_x = xq.repeat_interleave(2, dim=0)
        task_y = torch.arange(2, dtype=dtype).repeat(xq.shape[0])
        buffers = {k: v.detach() for k, v in self.model.named_buffers()}
        params = {
            k: v.detach().unsqueeze(0).expand(num_tasks, *v.shape).clone() for k, v in self.model.named_parameters()
        }
        data_x, data_y = self.data_x, self.data_y
        weights = torch.cat([torch.ones_like(data_y), torch.full((1,), self.k_query, dtype=dtype)])
        total_weight = weights.sum()

        def task_loss(p: dict, xq1: torch.Tensor, yq1: torch.Tensor) -> torch.Tensor:
            logp = self._log_probs(p, buffers, torch.cat([data_x, xq1[None]]))
            y = torch.cat([data_y, yq1[None]])
            ce = -(y * logp[:, 1] + (1.0 - y) * logp[:, 0])
            return (weights * ce).sum() / total_weight

        grads_of = vmap(grad(task_loss))
        active = torch.ones(num_tasks, dtype=torch.bool)
        if self.optimizer == "adam":
            beta1, beta2, eps = 0.9, 0.999, 1e-8
            exp_avg = {k: torch.zeros_like(v) for k, v in params.items()}
            exp_avg_sq = {k: torch.zeros_like(v) for k, v in params.items()}
            step_count = torch.zeros(num_tasks, dtype=dtype)
        steps_run = 0
        for _ in range(self.steps_per_query):
            g = grads_of(params, task_x, task_y)
            grad_norm = torch.sqrt(sum(v.pow(2).reshape(num_tasks, -1).sum(1) for v in g.values()))
            # Converged tasks freeze for good: their gradient, hence their criterion, no longer changes.
            active = active & (grad_norm > self.tol)
            if not bool(active.any()):  # one sync per step; fine for the slow reference
                break
            steps_run += 1
            if self.optimizer == "adam":
                step_count = step_count + active.to(dtype)
                bias1 = 1.0 - beta1 ** step_count.clamp_min(1)
                bias2 = 1.0 - beta2 ** step_count.clamp_min(1)
            for k, v in params.items():
                mask = active.view(-1, *([1] * (v.ndim - 1)))
                if self.optimizer == "gd":
                    new = v - self.lr * g[k]
                else:
                    m = torch.where(mask, beta1 * exp_avg[k] + (1 - beta1) * g[k], exp_avg[k])
                    s = torch.where(mask, beta2 * exp_avg_sq[k] + (1 - beta2) * g[k].pow(2), exp_avg_sq[k])
                    exp_avg[k], exp_avg_sq[k] = m, s
                    shape = (-1, *([1] * (v.ndim - 1)))
                    denom = (s / bias2.view(shape)).sqrt() + eps
                    new = v - self.lr * (m / bias1.view(shape)) / denom
                params[k] = torch.where(mask, new, v)
        self.last_query_steps = steps_run
        logp = vmap(lambda p, x1: self._log_probs(p, buffers, x1[None])[0])(params, task_x)  # [T, 2]
        own = logp.gather(1, task_y.long()[:, None]).reshape(-1, 2)  # [Q, 2]: log p_θ0(0|x), log p_θ1(1|x)
        return own.reshape(*lead, 2)

    @torch.no_grad()
    def p_success(self, x: torch.Tensor) -> torch.Tensor:
        """``p_CNML(1|x)`` for queries ``[..., d]``, shape ``[...]``."""
        # vmap(grad) builds its own graphs, so no_grad here only stops a graph to the model's parameters.
        with torch.enable_grad():
            logp = self.label_log_likelihoods(x)
        # p1 / (p0 + p1) computed in log space: stable when both likelihoods are tiny.
        return torch.sigmoid(logp[..., 1] - logp[..., 0])

    def extra_repr(self) -> str:
        return (
            f"in_features={self.in_features}, steps_per_query={self.steps_per_query}, lr={self.lr}, "
            f"optimizer={self.optimizer!r}, tol={self.tol}, k_query={self.k_query}"
        )
