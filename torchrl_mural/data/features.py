"""The one way the package reads a model's input from a tensordict: named entries, concatenated on the last dim."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

__all__ = ["gather_features"]


def _key_name(key: NestedKey) -> str:
    """A key as a user writes it: ``'observation'`` or ``('next', 'observation')``, never an escaped string."""
    return repr(key) if isinstance(key, str) else "(" + ", ".join(repr(k) for k in key) + ")"


def gather_features(
    tensordict: TensorDictBase,
    keys: Sequence[NestedKey],
    *,
    dtype: torch.dtype | None = None,
    owner: str = "gather_features",
) -> torch.Tensor:
    """The entries ``keys`` of ``tensordict`` concatenated on the last dim, optionally cast to ``dtype``.

    An entry with no feature dimension (one value per batch element) gets one. A missing key raises a ``KeyError``
    naming ``owner`` (e.g. the transform that asked) and the keys that are there.

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"observation": torch.zeros(4, 2), "phase": torch.ones(4)}, batch_size=[4])
        >>> gather_features(td, ["observation", "phase"]).shape
        torch.Size([4, 3])
    """
    parts = []
    for key in keys:
        value = tensordict.get(key, None)
        if value is None:
            present = ", ".join(sorted(_key_name(k) for k in tensordict.keys(True, True)))
            raise KeyError(f"{owner}: in_key {_key_name(key)} is missing from the tensordict with keys [{present}].")
        parts.append(value.unsqueeze(-1) if value.ndim == tensordict.batch_dims else value)
    if dtype is not None:
        parts = [p.to(dtype) for p in parts]
    return parts[0] if len(parts) == 1 else torch.cat(parts, dim=-1)
