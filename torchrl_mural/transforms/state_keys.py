"""Keys and entries shared by the transforms that score states: key lists, the state, the transition's next half."""
from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import Transform

from torchrl_mural.data.features import gather_features

__all__ = ["SCORES", "as_key_list", "gather_state", "next_entry", "out_key_is_new"]

SCORES = ("state", "next_state")  # which state a per-transition reward scores: s_t or s_t+1


def as_key_list(name: str, keys: NestedKey | Sequence[NestedKey] | None, default: list[NestedKey]) -> list[NestedKey]:
    """Normalise ``keys`` to a non-empty list of keys, rejecting keys that start with ``"next"``."""
    if keys is None:
        keys = default
    if isinstance(keys, (str, tuple)):
        keys = [keys]
    keys = list(keys)
    if not keys:
        raise ValueError(f"{name} must name at least one key, got an empty list.")
    for key in keys:
        if not isinstance(key, (str, tuple)) or (isinstance(key, tuple) and not all(isinstance(k, str) for k in key)):
            raise ValueError(f"{name} must be str or tuple-of-str keys, got {key!r}.")
        first = key if isinstance(key, str) else (key[0] if key else "")
        if first == "next":
            raise ValueError(
                f"{name} are relative to one step and must not start with 'next', got {key!r}: the transform reads "
                "s_t from the root and s_t+1 from 'next' itself (see the score argument)."
            )
    return keys


def gather_state(transform: Transform, tensordict: TensorDictBase) -> torch.Tensor:
    """The transform's ``in_keys`` entries of ``tensordict`` (:func:`~torchrl_mural.data.gather_features`), with a
    ``KeyError`` naming the transform for a missing key."""
    return gather_features(tensordict, transform.in_keys, owner=type(transform).__name__)


def next_entry(transform: Transform, tensordict: TensorDictBase) -> TensorDictBase:
    """The ``"next"`` half of whole transitions (collector batches, buffer samples), or a clear ``KeyError``."""
    next_tensordict = tensordict.get("next", None)
    if next_tensordict is None:
        raise KeyError(
            f"{type(transform).__name__}.forward expects transitions with a 'next' entry (collector batches, "
            f"replay-buffer samples), got keys {sorted(map(str, tensordict.keys()))}."
        )
    return next_tensordict


def out_key_is_new(transform: Transform) -> bool:
    """Whether ``transform.out_keys[0]`` is absent from the specs of the env below the transform (no env: False)."""
    parent = transform.parent
    if parent is None:
        return False
    key = transform.out_keys[0]
    return key not in parent.full_reward_spec.keys(True, True) and key not in parent.full_observation_spec.keys(True, True)
