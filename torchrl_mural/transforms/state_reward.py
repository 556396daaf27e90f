"""The base of every transform that writes a reward from a state: keys, placements, specs; and its helpers."""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from torchrl_mural.data.features import gather_features

__all__ = ["SCORES", "StateRewardTransform", "as_key_list", "gather_state", "next_entry", "out_key_is_new"]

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
    return key not in parent.full_reward_spec.keys(True, True) and key not in parent.full_observation_spec.keys(
        True, True
    )


def _like(reward: torch.Tensor, next_tensordict: TensorDictBase, key: NestedKey) -> torch.Tensor:
    """``reward`` in the dtype of the entry it overwrites (a float64 dm_control reward stays float64, as its spec);
    a new key keeps float32, the dtype its spec is registered with."""
    old = next_tensordict.get(key, None)
    return reward.to(old.dtype) if isinstance(old, torch.Tensor) and old.dtype != reward.dtype else reward


class StateRewardTransform(Transform):
    """Base class: write ``reward(s)`` of ``s = s_t`` or ``s_t+1`` into ``("next", out_key)`` of each transition.

    Subclasses implement :meth:`reward` (states ``[..., d]`` -> float32 ``[..., 1]``, no gradient, no side
    effects). ``additive = False`` overwrites the entry (keeping its dtype); ``additive = True`` adds to it (or
    creates it), so bonuses stack after a learned reward in a ``Compose``. The three placements:

    * **env** (``TransformedEnv`` / ``append_transform``): :meth:`_step` scores each step; with ``score="next_state"``
      :meth:`_call` also works from the t+1 half alone;
    * **collector postproc** and **replay buffer** (``rb.append_transform(t)``): :meth:`forward` scores whole
      transitions, ``s_t`` from the root ``in_keys`` and ``s_t+1`` from ``("next", in_key)``.

    Specs: an existing key (``"reward"``) changes no spec; a new out key is registered as an ``Unbounded`` float32
    leaf of the **observation** spec (a second reward key would make ``env.reward_key`` raise), and :meth:`_reset`
    writes zeros for it.

    Keyword Args:
        in_keys (NestedKey or list of NestedKey, optional): keys concatenated into the state, relative to one step.
            Defaults to ``["observation"]``.
        out_keys (NestedKey or list of one NestedKey, optional): the reward key under ``"next"``. Defaults to
            ``["reward"]``.
        score (str): ``"state"`` (s_t) or ``"next_state"`` (s_t+1).
        scale (float): multiplies the reward (subclasses apply it in :meth:`reward`). Defaults to ``1.0``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> class MinusNorm(StateRewardTransform):
        ...     def reward(self, x):
        ...         return (-self.scale * x.norm(dim=-1, keepdim=True)).to(torch.float32)
        >>> env = TransformedEnv(PointMazeEnv("zigzag", batch_size=[2]), MinusNorm(score="state", out_keys=["r"]))
        >>> check_env_specs(env)
        >>> env.rollout(3)["next", "r"].shape
        torch.Size([2, 3, 1])
    """

    additive: bool = False
    # Whether collecting changes the reward of stored states (a count table grows with every collected batch).
    changes_when_collecting: bool = False
    # Whether the reward's model changes during training (fits, counts). A copy of such a transform in another
    # process (a ParallelEnv worker, a multiprocess collector's env) would score with a model that never sees the
    # main process's updates, so it refuses to run there; a stateless subclass sets this to False.
    follows_training: bool = True

    def __init__(
        self,
        *,
        in_keys: NestedKey | Sequence[NestedKey] | None = None,
        out_keys: NestedKey | Sequence[NestedKey] | None = None,
        score: Literal["state", "next_state"],
        scale: float = 1.0,
    ) -> None:
        if score not in SCORES:
            raise ValueError(f"score must be one of {SCORES}, got {score!r}.")
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale):
            raise ValueError(f"scale must be a finite number, got {scale!r}.")
        in_keys = as_key_list("in_keys", in_keys, ["observation"])
        out_keys = as_key_list("out_keys", out_keys, ["reward"])
        if len(out_keys) != 1:
            raise ValueError(f"out_keys must hold exactly one reward key, got {out_keys!r}.")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.score = score
        self.scale = float(scale)
        self._home_pid = os.getpid()

    @property
    def out_key(self) -> NestedKey:
        """The reward key (written under ``"next"``)."""
        return self.out_keys[0]

    # ------------------------------------------------------------------ to implement
    def reward(self, x: torch.Tensor) -> torch.Tensor:
        """The reward ``[..., 1]`` (float32, no gradient) of states ``x`` ``[..., d]``; must change no statistics."""
        raise NotImplementedError(f"{type(self).__name__} must implement reward(x).")

    # ------------------------------------------------------------------ processes
    def _stale_copy_message(self, where: str) -> str:
        return (
            f"{type(self).__name__} cannot score inside {where}: its model is trained in the main process and a "
            "copy in a worker never sees those updates (its rewards would go stale without an error). Put the "
            "transform on the batched env instead, TransformedEnv(ParallelEnv(n, make_env), transform), or label "
            "collected transitions (Collector(..., postproc=transform), rb.append_transform(transform), or "
            "torchrl_mural.training.RewardPipeline)."
        )

    def _check_batched_worker_compat(self) -> None:
        # TorchRL calls this on the transforms of every worker env when a SerialEnv or ParallelEnv is built. A
        # SerialEnv steps its workers in this process (they share the model): only a ParallelEnv is refused.
        if not self.follows_training:
            return
        from torchrl.envs import ParallelEnv

        frame = sys._getframe(1)
        while frame is not None:
            if isinstance(frame.f_locals.get("self"), ParallelEnv):
                raise RuntimeError(self._stale_copy_message("a ParallelEnv worker"))
            frame = frame.f_back

    def _check_process(self) -> None:
        if self.follows_training and os.getpid() != getattr(self, "_home_pid", os.getpid()):
            raise RuntimeError(self._stale_copy_message(f"process {os.getpid()} (it was built in {self._home_pid})"))

    # ------------------------------------------------------------------ helpers
    def _gather(self, tensordict: TensorDictBase) -> torch.Tensor:
        self._check_process()
        return gather_state(self, tensordict)

    def _write(self, tensordict: TensorDictBase, key: NestedKey, value: torch.Tensor) -> None:
        if self.additive:
            current = tensordict.get(key, None)
            tensordict.set(key, value if current is None else current + value.to(current.dtype))
        else:
            tensordict.set(key, _like(value, tensordict, key))

    def _scored(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> torch.Tensor:
        return self.reward(self._gather(tensordict if self.score == "state" else next_tensordict))

    # ------------------------------------------------------------------ env placement
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        self._write(next_tensordict, self.out_key, self._scored(tensordict, next_tensordict))
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        # Only the t+1 half of a transition reaches _call (Compose._call, invert=True buffers).
        if self.score == "state":
            raise RuntimeError(
                f"{type(self).__name__} with score='state' needs s_t and cannot run from _call, which only sees "
                "s_t+1: put it on an env (TransformedEnv / append_transform), a collector postproc, or a replay "
                "buffer with append_transform(t) (not invert=True)."
            )
        self._write(next_tensordict, self.out_key, self.reward(self._gather(next_tensordict)))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        # A new key lives in the observation spec, so reset outputs carry it too: no reward before the first step.
        if self._is_new_key() and self.out_key not in tensordict_reset.keys(True, True):
            shape = self._gather(tensordict_reset).shape[:-1]
            tensordict_reset.set(
                self.out_key, torch.zeros(*shape, 1, dtype=torch.float32, device=tensordict_reset.device)
            )
        return tensordict_reset

    # ------------------------------------------------------------------ collector / replay-buffer placement
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Score whole transitions (collector batches, buffer samples) and write ``("next", out_key)``."""
        return self.relabel(tensordict)

    def relabel(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write ``("next", out_key)`` of whole transitions from the current model, with no other side effect
        (what :meth:`forward` does; bonuses that count states count them in :meth:`forward` only)."""
        next_tensordict = next_entry(self, tensordict)
        self._write(tensordict, unravel_key(("next", self.out_key)), self._scored(tensordict, next_tensordict))
        return tensordict

    # ------------------------------------------------------------------ specs
    def _is_new_key(self) -> bool:
        """Whether the out key is absent from the specs of the env below this transform (so we register it)."""
        return out_key_is_new(self)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        parent = self.parent
        key = self.out_key
        if not self._is_new_key() or key in observation_spec.keys(True, True):
            return observation_spec
        first = self.in_keys[0]
        state_specs = [observation_spec]
        if parent is not None:
            state_specs.append(parent.full_state_spec)
        for spec in state_specs:
            if first in spec.keys(True, True):
                shape = spec[first].shape
                # A scalar-per-element input (no feature dim) gets one, as in _gather.
                lead = shape if len(shape) == len(spec.shape) else shape[:-1]
                device = spec[first].device
                break
        else:
            raise KeyError(
                f"{type(self).__name__}: in_key {first!r} is not in the env's observation or state spec "
                f"(keys {list(observation_spec.keys(True, True))})."
            )
        observation_spec[key] = Unbounded(shape=(*lead, 1), dtype=torch.float32, device=device)
        return observation_spec
