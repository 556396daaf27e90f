"""The VICE success classifier: a maximum-likelihood MLP with BCE, mixup and L2 weight decay."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from torchrl_mural.nml.base import SuccessClassifier, check_features, check_labelled_sets, check_positive

__all__ = ["MLEClassifier", "mixup", "make_mlp"]


def make_mlp(in_features: int, hidden_sizes: Sequence[int], out_features: int) -> nn.Sequential:
    """``in_features -> [Linear -> ReLU] * len(hidden_sizes) -> Linear(out_features)``, PyTorch default init."""
    if len(hidden_sizes) == 0:
        raise ValueError("hidden_sizes must name at least one hidden layer, got an empty sequence.")
    layers: list[nn.Module] = []
    width = in_features
    for h in hidden_sizes:
        if isinstance(h, bool) or int(h) != h or h < 1:
            raise ValueError(f"hidden_sizes must be positive integers, got {tuple(hidden_sizes)!r}.")
        layers += [nn.Linear(width, int(h)), nn.ReLU()]
        width = int(h)
    layers.append(nn.Linear(width, out_features))
    return nn.Sequential(*layers)


def mixup(x: torch.Tensor, y: torch.Tensor, alpha: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Mix a batch with a shuffled copy of itself: ``lam * (x, y) + (1 - lam) * (x[perm], y[perm])``.

    ``lam ~ Beta(alpha, alpha)`` is drawn per sample (as the authors' ``misc/utils.py::mixup``). The labels stay float
    soft labels: the authors fed them to an ``int32`` placeholder, which truncates every mixed label below 1 to 0
    (notes §3.1, §7.6); we deliberately do not reproduce that.

    Args:
        x (Tensor): features ``[B, d]``.
        y (Tensor): labels ``[B]`` in [0, 1] (cast to ``x``'s float dtype).
        alpha (float): Beta concentration, > 0.

    Returns:
        ``(x_mixed [B, d], y_mixed [B])``, both floating.

    Examples:
        >>> xm, ym = mixup(torch.tensor([[0.0], [1.0]]), torch.tensor([0.0, 1.0]), alpha=1.0)
        >>> bool(torch.allclose(xm[:, 0], ym))  # on this data the mixed label equals the mixed feature
        True
    """
    check_positive("mixup_alpha", alpha)
    y = y.to(x.dtype)
    lam = torch.distributions.Beta(float(alpha), float(alpha)).sample((x.shape[0],)).to(x.dtype)
    perm = torch.randperm(x.shape[0], device=x.device)
    x_mixed = lam[:, None] * x + (1.0 - lam[:, None]) * x[perm]
    y_mixed = lam * y + (1.0 - lam) * y[perm]
    return x_mixed, y_mixed


class MLEClassifier(SuccessClassifier):
    """The VICE classifier: an MLP with one logit trained by maximum likelihood (BCE) on balanced minibatches.

    Each :meth:`fit` call performs ``num_steps`` Adam steps, warm-started from the current weights and optimizer state
    (the authors' ``n_VICE`` classifier steps per RL epoch). Every step draws ``batch_size`` success examples and
    ``batch_size`` visited states with replacement (the authors: 128 + 128), optionally mixes them up, and minimises

        BCE(f(x), y) + weight_decay * sum_W ||W||^2

    over the weight matrices (not the biases), the Keras ``l2(5e-3)`` kernel regulariser of the authors' network.

    Deviations from the authors' code (notes §3.1, §7): the L2 term really enters the loss (in their TF graph it was
    probably never added); mixup labels stay float (they were truncated by an ``int32`` placeholder); the loss is the
    plain BCE of the classifier logit, not VICE's 2-way softmax over ``[log pi(a|s), f(s)]`` — the policy term belongs
    to the RL loss, not to this state-only classifier.

    Args:
        in_features (int): state dimension ``d``.
        hidden_sizes (sequence of int): hidden widths (default (256, 256), as VICE).
        lr (float): Adam step size (default 1e-4, as VICE).
        weight_decay (float): L2 coefficient in the loss, >= 0 (default 5e-3, as VICE).
        mixup_alpha (float): Beta(alpha, alpha) mixup; 0 disables it (the released variants' value).
        batch_size (int): examples drawn from each class per step.

    Examples:
        >>> clf = MLEClassifier(2, hidden_sizes=(32,), lr=1e-2)
        >>> clf = clf.fit(torch.ones(8, 2), torch.zeros(8, 2), num_steps=50)
        >>> clf.p_success(torch.ones(3, 2)).shape
        torch.Size([3])
    """

    # the training script's VICE schedule: n_VICE = 2 steps per epoch, one at RL epoch 0 (conf/classifier/mle.yaml)
    default_fit_steps = 2
    default_initial_fit_steps = 1

    def __init__(
        self,
        in_features: int,
        *,
        hidden_sizes: Sequence[int] = (256, 256),
        lr: float = 1e-4,
        weight_decay: float = 5e-3,
        mixup_alpha: float = 0.0,
        batch_size: int = 128,
    ) -> None:
        super().__init__()
        if isinstance(in_features, bool) or int(in_features) != in_features or in_features < 1:
            raise ValueError(f"in_features must be a positive integer, got {in_features!r}.")
        check_positive("lr", lr)
        for name, value in (("weight_decay", weight_decay), ("mixup_alpha", mixup_alpha)):
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}.")
        if isinstance(batch_size, bool) or int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}.")
        self.in_features = int(in_features)
        self.lr = float(lr)
        self.weight_decay = float(weight_decay)
        self.mixup_alpha = float(mixup_alpha)
        self.batch_size = int(batch_size)
        self.net = make_mlp(self.in_features, tuple(hidden_sizes), 1)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=self.lr)

    def logit(self, x: torch.Tensor) -> torch.Tensor:
        """The classifier logit ``f(x) = log p / (1 - p)``, shape ``[...]`` for ``x`` of shape ``[..., d]``.

        VICE uses this raw logit as its reward.
        """
        x = check_features(x, self.in_features, "x", self.param_device)
        return self.net(x.to(self.net[0].weight.dtype)).squeeze(-1)  # e.g. float64 dm_control states

    def p_success(self, x: torch.Tensor) -> torch.Tensor:
        """``sigmoid(f(x))``, shape ``[...]``."""
        return torch.sigmoid(self.logit(x))

    def regularization(self) -> torch.Tensor:
        """``weight_decay * sum ||W||^2`` over the weight matrices (the Keras kernel regulariser; biases excluded)."""
        weights = [m.weight for m in self.net.modules() if isinstance(m, nn.Linear)]
        return self.weight_decay * sum(w.pow(2).sum() for w in weights)

    def loss(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Mean BCE with (soft) float labels ``y`` in [0, 1] plus the L2 term."""
        bce = F.binary_cross_entropy_with_logits(self.net(x).squeeze(-1), y.to(x.dtype))
        return bce + self.regularization()

    def fit(self, positives: torch.Tensor, negatives: torch.Tensor, *, num_steps: int = 1) -> MLEClassifier:
        """Take ``num_steps`` gradient steps on balanced minibatches of ``positives`` and ``negatives`` ``[N, d]``.

        Returns ``self``; weights and the Adam state persist across calls (warm start).
        """
        positives, negatives = check_labelled_sets(positives, negatives, self.in_features, self.param_device)
        if isinstance(num_steps, bool) or int(num_steps) != num_steps or num_steps < 1:
            raise ValueError(f"num_steps must be a positive integer, got {num_steps!r}.")
        dtype = self.net[0].weight.dtype
        positives, negatives = positives.to(dtype), negatives.to(dtype)
        b = self.batch_size
        labels = torch.cat([torch.ones(b, dtype=dtype), torch.zeros(b, dtype=dtype)])
        self.train()
        for _ in range(int(num_steps)):
            # Sampling with replacement, as the authors' replay pool and goal-example sampler do.
            x = torch.cat(
                [
                    positives[torch.randint(positives.shape[0], (b,))],
                    negatives[torch.randint(negatives.shape[0], (b,))],
                ]
            )
            y = labels
            if self.mixup_alpha > 0:
                x, y = mixup(x, y, self.mixup_alpha)
            self.optimizer.zero_grad(set_to_none=True)
            self.loss(x, y).backward()
            self.optimizer.step()
        self.eval()
        return self

    def extra_repr(self) -> str:
        return (
            f"in_features={self.in_features}, lr={self.lr}, weight_decay={self.weight_decay}, "
            f"mixup_alpha={self.mixup_alpha}, batch_size={self.batch_size}"
        )
