"""Pairs of states from the same trajectory with their time gap: the training data of dynamical distances."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

__all__ = ["later_states", "sample_trajectory_pairs"]


def _features(td: TensorDictBase, keys: Sequence[NestedKey]) -> torch.Tensor:
    return torch.cat([td.get(k).to(torch.float32) for k in keys], dim=-1)


def later_states(
    storage: TensorDictBase,
    *,
    traj_key: NestedKey = ("collector", "traj_ids"),
    step_key: NestedKey = "step_count",
) -> torch.Tensor:
    """For each stored transition, how many later states of its trajectory follow it in the storage ``[N]``.

    Consecutive entries belong together when they have the same trajectory id and step counts that increase by one.
    """
    n = storage.shape[0]
    if n == 0:
        raise ValueError("storage is empty: collect transitions before sampling trajectory pairs.")
    for key in (traj_key, step_key):
        if storage.get(key, None) is None:
            raise KeyError(f"storage lacks the key {key!r} needed to find trajectories.")
    traj = storage.get(traj_key).reshape(n)
    step = storage.get(step_key).reshape(n)
    continues = torch.zeros(n, dtype=torch.bool)
    continues[1:] = (traj[1:] == traj[:-1]) & (step[1:] == step[:-1] + 1)
    segment = torch.cumsum(~continues, 0) - 1
    last = (torch.cumsum(torch.bincount(segment), 0) - 1)[segment]
    return last - torch.arange(n)


def sample_trajectory_pairs(
    storage: TensorDictBase,
    batch_size: int,
    *,
    max_gap: int,
    in_keys: Sequence[NestedKey] = ("observation",),
    traj_key: NestedKey = ("collector", "traj_ids"),
    step_key: NestedKey = "step_count",
    generator: torch.Generator | None = None,
    later: torch.Tensor | None = None,
) -> TensorDict:
    """Draw ``(s_i, s_j, j - i)`` with ``s_j`` at most ``max_gap - 1`` steps later in the same trajectory.

    ``storage`` holds transitions in time order per trajectory (collector batches flattened env by env, as a
    :class:`~torchrl.data.LazyTensorStorage` of ``batch.reshape(-1)`` does). As the authors' DDL (notes §3.4),
    ``i`` is uniform over the stored transitions and ``j`` uniform among ``i`` and the later states of its
    trajectory (within ``max_gap``). Trajectories are read from the data, not assumed: consecutive entries belong
    together when they have the same trajectory id and step counts that increase by one, so pairs never cross an
    episode or a batch boundary (the authors assumed boundaries at multiples of the episode length).

    Args:
        storage (TensorDictBase): stored transitions ``[N]`` with ``in_keys``, ``traj_key`` and ``step_key``.
        batch_size (int): pairs to return.

    Keyword Args:
        max_gap (int): the gap ``j - i`` is below ``max_gap`` (the episode length covers every pair).
        in_keys: state keys, concatenated. traj_key / step_key: trajectory id and step counter keys.
        generator: random generator.
        later: :func:`later_states` of this storage, when already computed (it costs a pass over the storage).

    Returns:
        A TensorDict ``[batch_size]`` with ``observation``, ``other_observation`` and ``distance`` (float steps).

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> batch = next(iter(Collector(PointMazeEnv("zigzag", batch_size=[2]), None, frames_per_batch=40,
        ...                             total_frames=40)))
        >>> pairs = sample_trajectory_pairs(batch.reshape(-1), 16, max_gap=10)
        >>> pairs["distance"].shape, bool((pairs["distance"] < 10).all())
        (torch.Size([16]), True)
    """
    if batch_size < 1 or max_gap < 1:
        raise ValueError(f"batch_size and max_gap must be >= 1, got {batch_size} and {max_gap}.")
    if later is None:
        later = later_states(storage, traj_key=traj_key, step_key=step_key)
    n = storage.shape[0]
    later = later.clamp_max(max_gap - 1)
    i = torch.randint(n, (batch_size,), generator=generator)
    k = (torch.rand(batch_size, generator=generator) * (later[i] + 1)).long().minimum(later[i])
    j = i + k
    return TensorDict(
        {
            "observation": _features(storage[i], in_keys),
            "other_observation": _features(storage[j], in_keys),
            "distance": k.to(torch.float32),
        },
        batch_size=[batch_size],
    )
