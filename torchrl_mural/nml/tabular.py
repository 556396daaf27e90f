"""Exact CNML for discrete states (Theorem 1): p_CNML(success | s) = (G(s) + 1) / (N(s) + G(s) + 2)."""

from __future__ import annotations

from typing import Protocol

import torch

from torchrl_mural.nml.base import SuccessClassifier, check_features

__all__ = ["Discretizer", "TabularCNML"]


class Discretizer(Protocol):
    """What :class:`TabularCNML` needs of a discretizer (e.g. :class:`~torchrl_mural.data.GridDiscretizer`): a
    map of states ``[..., in_features]`` to integer ids in ``[0, num_cells)``."""

    in_features: int
    num_cells: int

    def __call__(self, x: torch.Tensor) -> torch.Tensor: ...


class TabularCNML(SuccessClassifier):
    """Exact conditional NML of a tabular (one parameter per state) success classifier, from counts.

    For a state visited ``N(s)`` times by the policy (negatives) and present ``G(s)`` times among the success examples
    (positives), the MLE after appending ``(s, 1)`` gives ``(G+1)/(N+G+1)`` to success, after appending ``(s, 0)`` it
    gives ``(N+1)/(N+G+1)`` to failure, and normalising yields Theorem 1 of the paper (appendix A.1):
    ``p = (G + 1) / (N + G + 2)``. A never-successful state gets the inverse count ``1 / (N + 2)``; an unseen state
    gets 1/2. This is the "idealized NML" reward of the appendix's Fig. 11 and 13.

    Counts are ``int64`` buffers (exact, and part of ``state_dict``); updates are vectorised with ``bincount``.

    Args:
        num_states (int): number of discrete states; ids must lie in ``[0, num_states)``.
        discretizer (Discretizer, optional): e.g. a :class:`~torchrl_mural.data.GridDiscretizer`; maps continuous
            states ``[..., d]`` to ids. When given,
            :meth:`fit`, :meth:`update` and :meth:`p_success` take continuous states ``[..., d]``, ``in_features``
            is ``d`` and ``num_states`` defaults to ``discretizer.num_cells``. Without it they take integer ids of
            any shape (no feature dimension) and ``in_features`` is ``None``.

    Examples:
        >>> cnml = TabularCNML(4)
        >>> cnml = cnml.fit(positives=torch.tensor([3, 3]), negatives=torch.tensor([0, 0, 0, 3]))
        >>> cnml.p_success(torch.tensor([0, 1, 3]))  # 1/(3+2), unseen 1/2, (2+1)/(1+2+2)
        tensor([0.2000, 0.5000, 0.6000])
        >>> cnml.add_negatives(torch.tensor([1, 1]))
        >>> cnml.p_success(torch.tensor(1))
        tensor(0.2500)
    """

    def __init__(self, num_states: int | None = None, *, discretizer: Discretizer | None = None) -> None:
        super().__init__()
        if num_states is None:
            if discretizer is None:
                raise ValueError("num_states is required when no discretizer is given.")
            num_states = discretizer.num_cells
        if isinstance(num_states, bool) or int(num_states) != num_states or num_states < 1:
            raise ValueError(f"num_states must be a positive integer, got {num_states!r}.")
        num_states = int(num_states)
        if discretizer is not None and discretizer.num_cells != num_states:
            raise ValueError(f"num_states ({num_states}) must equal discretizer.num_cells ({discretizer.num_cells}).")
        self.num_states = num_states
        self.discretizer = discretizer
        self.in_features = discretizer.in_features if discretizer is not None else None
        self.register_buffer("negative_counts", torch.zeros(num_states, dtype=torch.long))
        self.register_buffer("positive_counts", torch.zeros(num_states, dtype=torch.long))

    # ----------------------------------------------------------------------------------------------------- inputs
    def state_ids(self, x: torch.Tensor, name: str = "ids") -> torch.Tensor:
        """Validated integer ids of ``x``: discretized states if a discretizer is set, else ``x`` itself."""
        if self.discretizer is not None:
            return self.discretizer(check_features(x, self.in_features, name))
        if not isinstance(x, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor of integer state ids, got {type(x).__name__}.")
        if x.is_floating_point() or x.is_complex() or x.dtype == torch.bool:
            raise ValueError(
                f"{name} must be an integer tensor of state ids in [0, {self.num_states}), got dtype {x.dtype} "
                "(pass a discretizer to use continuous states)."
            )
        if x.numel() and (x.min() < 0 or x.max() >= self.num_states):
            raise ValueError(
                f"{name} must lie in [0, {self.num_states}), got values in [{int(x.min())}, {int(x.max())}]."
            )
        return x.to(torch.long)

    # ---------------------------------------------------------------------------------------------------- updates
    def reset(self) -> None:
        """Zero all counts."""
        self.negative_counts.zero_()
        self.positive_counts.zero_()

    def add_negatives(self, x: torch.Tensor) -> None:
        """Count the visited states ``x`` (ids of any shape, or states ``[..., d]`` with a discretizer) as N(s)."""
        self.negative_counts += torch.bincount(self.state_ids(x, "negatives").flatten(), minlength=self.num_states)

    def add_positives(self, x: torch.Tensor) -> None:
        """Count the success examples ``x`` as G(s)."""
        self.positive_counts += torch.bincount(self.state_ids(x, "positives").flatten(), minlength=self.num_states)

    def update(self, x: torch.Tensor, labels: torch.Tensor) -> None:
        """Count a labelled batch: ``labels`` (shape of the ids, values in {0, 1}) 1 = success example, 0 = visit."""
        ids = self.state_ids(x, "ids")
        if not isinstance(labels, torch.Tensor):
            labels = torch.as_tensor(labels)
        if labels.shape != ids.shape:
            raise ValueError(
                f"labels must have the shape of the state ids {tuple(ids.shape)}, got {tuple(labels.shape)}."
            )
        positive = labels == 1
        if not (positive | (labels == 0)).all():
            raise ValueError("labels must be 0 or 1.")
        ids, positive = ids.flatten(), positive.flatten().to(torch.long)
        self.positive_counts.index_add_(0, ids, positive)
        self.negative_counts.index_add_(0, ids, 1 - positive)

    def fit(self, positives: torch.Tensor, negatives: torch.Tensor) -> TabularCNML:
        """Replace the counts by those of ``positives`` (success examples) and ``negatives`` (visited states).

        Both must be non-empty (the shared classifier interface); use :meth:`add_positives` / :meth:`add_negatives`
        to count incrementally, where empty batches are allowed.
        """
        pos_ids = self.state_ids(positives, "positives")
        neg_ids = self.state_ids(negatives, "negatives")
        for name, ids in (("positives", pos_ids), ("negatives", neg_ids)):
            if ids.numel() == 0:
                raise ValueError(f"{name} is empty: a success classifier needs at least one example of each class.")
        # Counted from the ids directly, so continuous states are discretized once.
        self.positive_counts.copy_(torch.bincount(pos_ids.flatten(), minlength=self.num_states))
        self.negative_counts.copy_(torch.bincount(neg_ids.flatten(), minlength=self.num_states))
        return self

    # -------------------------------------------------------------------------------------------------- queries
    def p_success(self, x: torch.Tensor) -> torch.Tensor:
        """Theorem 1 for each queried state: ``(G + 1) / (N + G + 2)``, shape of the ids, default float dtype."""
        ids = self.state_ids(x, "x")
        g = self.positive_counts[ids].to(torch.float64)
        n = self.negative_counts[ids].to(torch.float64)
        # float64 division then one rounding: the result is the correctly rounded ratio of the exact counts.
        return ((g + 1.0) / (n + g + 2.0)).to(torch.get_default_dtype())

    def extra_repr(self) -> str:
        return f"num_states={self.num_states}"
