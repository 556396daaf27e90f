"""Exploration bonuses added to a reward: state counts (VICE + count bonus) and random network distillation.

Both work in the three placements of :class:`~torchrl_mural.transforms.ClassifierRewardTransform` (env, collector
postproc, replay buffer) and *add* ``scale * bonus(s)`` to ``("next", out_key)`` (or create it), so they stack
after a classifier reward: ``Compose(ClassifierRewardTransform(...), CountBonusTransform(...))``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn

from torchrl_mural.data.grid import GridDiscretizer
from torchrl_mural.nml.base import check_features
from torchrl_mural.transforms.state_reward import StateRewardTransform, gather_state, next_entry

__all__ = ["StateBonusTransform", "CountBonusTransform", "RNDBonusTransform"]


def _input_width(network: nn.Module) -> int | None:
    """The input width of a network's first linear layer (``None``: none, or not initialised yet)."""
    for module in network.modules():
        if isinstance(module, nn.Linear) and not isinstance(module, nn.LazyLinear):
            return module.in_features
        if isinstance(module, nn.LazyLinear):
            return None
    return None


class StateBonusTransform(StateRewardTransform):
    """Base class: add ``scale * bonus(s)`` to the reward of each transition (``s = s_t`` or ``s_t+1``).

    An additive :class:`~torchrl_mural.transforms.StateRewardTransform` (its :meth:`reward` is the scaled bonus)
    whose statistics follow the visited states.

    Subclasses implement :meth:`bonus` (``[..., d] -> [...]``, no side effects) and may override :meth:`observe`,
    which is called with the states the agent visited (to update counts); ``observe`` runs

    * on an **env** in :meth:`_step`, with each new state ``s_t+1``;
    * as a **collector postproc** in :meth:`forward`, with the batch's ``("next", in_keys)`` states;
    * on a **replay buffer** when data is *added* (``rb.extend`` calls the transform's inverse), with the added
      transitions' next states; sampled batches are then scored with the *current* statistics and never observed
      twice (``forward`` does not observe once the transform has seen an ``extend``).

    Keyword Args:
        in_keys (NestedKey or list of NestedKey, optional): keys concatenated into the state. Defaults to
            ``["observation"]``.
        out_keys (NestedKey or list of one NestedKey, optional): the reward key under ``"next"`` that the bonus is
            added to (created when absent). Defaults to ``["reward"]``.
        scale (float, optional): multiplies the bonus. Defaults to ``1.0``.
        score (str, optional): ``"next_state"`` (default: the state the agent arrived in, as the authors' count
            env) or ``"state"``.
    """

    additive = True

    def __init__(
        self,
        *,
        in_keys: NestedKey | Sequence[NestedKey] | None = None,
        out_keys: NestedKey | Sequence[NestedKey] | None = None,
        scale: float = 1.0,
        score: Literal["state", "next_state"] = "next_state",
    ) -> None:
        super().__init__(in_keys=in_keys, out_keys=out_keys, score=score, scale=scale)
        self._observes_on_extend = False

    # ------------------------------------------------------------------ to implement
    def bonus(self, x: torch.Tensor) -> torch.Tensor:
        """The unscaled bonus ``[...]`` of states ``[..., d]``; must not change any statistics."""
        raise NotImplementedError

    def observe(self, x: torch.Tensor) -> None:
        """Record visited states ``[..., d]`` (nothing by default)."""

    # ------------------------------------------------------------------ helpers
    def _gather(self, tensordict: TensorDictBase) -> torch.Tensor:
        self._check_process()
        return gather_state(self, tensordict).to(torch.float32)

    def scaled_bonus(self, x: torch.Tensor) -> torch.Tensor:
        """``scale * bonus(x)`` as a float32 ``[..., 1]`` tensor without gradient."""
        if not torch.isfinite(x).all():
            raise ValueError(f"{type(self).__name__}: the states contain non-finite values (nan or inf).")
        with torch.no_grad():
            b = self.bonus(x)
            if b.shape != x.shape[:-1]:
                raise ValueError(f"bonus must map states [..., d] to [...]: got {tuple(b.shape)} for {tuple(x.shape)}.")
            return (self.scale * b.to(torch.float32)).unsqueeze(-1).detach()

    def reward(self, x: torch.Tensor) -> torch.Tensor:
        """What the bonus adds to the reward: :meth:`scaled_bonus`."""
        return self.scaled_bonus(x)

    # ------------------------------------------------------------------ env placement
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        with torch.no_grad():  # count the arrival state, then read the bonus (the authors' count env)
            self.observe(self._gather(next_tensordict))
        return super()._step(tensordict, next_tensordict)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        # Bonuses count the states they see; a t+1-only pass (invert=True buffers) is none of the placements above.
        raise RuntimeError(
            f"{type(self).__name__} cannot run from _call (only s_t+1, no step to count): put it on an env, a "
            "collector postproc, or a replay buffer with append_transform(t) (not invert=True)."
        )

    # ------------------------------------------------------------------ collector / replay-buffer placement
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Add the bonus to ``("next", out_key)`` of whole transitions (collector batches, buffer samples)."""
        next_tensordict = next_entry(self, tensordict)
        if not self._observes_on_extend:  # a collector postproc: these states are new
            with torch.no_grad():
                self.observe(self._gather(next_tensordict))
        return self.relabel(tensordict)

    def add_bonus(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Add the bonus of the current statistics to ``("next", out_key)`` of transitions; never observes
        (:meth:`relabel`: used by :meth:`forward` and to relabel stored transitions)."""
        return self.relabel(tensordict)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        # Replay buffer: rb.extend runs the inverse transforms on the added data; count it once, here.
        if self.parent is not None:  # on an env this is the action-side inverse of a step: _step counts
            return tensordict
        next_tensordict = tensordict.get("next", None)
        if next_tensordict is not None:
            self._observes_on_extend = True
            with torch.no_grad():
                self.observe(self._gather(next_tensordict))
        return tensordict


class CountBonusTransform(StateBonusTransform):
    """Count-based exploration bonus ``scale / count(cell(s)) ** power`` on a grid over a bounded state space.

    VICE + count bonus of the MURAL appendix: the authors' Point2D env counts visits in a 50x50 grid over
    ``[-4, 4]^2`` (a table initialised to 1, so a never-visited cell has count 1) and gives ``1/sqrt(count)``
    after counting the current state. Here too the table starts at 1 and a state is counted before its own
    bonus is read (``power=0.5`` by default; Ant used ``power=1``). The table is a buffer: it is saved in
    ``state_dict`` and moves with ``.to(device)``.

    Args:
        low, high: corners of the counted box, sequences of ``d`` numbers (they set the state dimension; a single
            number means d = 1); states outside fall in border cells.
        bins (int or sequence of int): cells per dimension. Defaults to ``50``.

    Keyword Args:
        power (float): the bonus is ``count ** -power``. Defaults to ``0.5``.
        in_keys, out_keys, scale, score: see :class:`StateBonusTransform`.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> env = TransformedEnv(PointMazeEnv("zigzag", batch_size=[2]),
        ...                      CountBonusTransform([-4.0, -4.0], [4.0, 4.0], bins=50, in_keys=["position"]))
        >>> check_env_specs(env)
        >>> td = env.rollout(3)
        >>> bool((td["next", "reward"] <= 1.0).all()), int(env.transform.counts.sum()) > 2500
        (True, True)
    """

    changes_when_collecting = True  # every collected batch adds to the counts

    def __init__(
        self,
        low: float | Sequence[float] | torch.Tensor,
        high: float | Sequence[float] | torch.Tensor,
        bins: int | Sequence[int] = 50,
        *,
        power: float = 0.5,
        in_keys: NestedKey | Sequence[NestedKey] | None = None,
        out_keys: NestedKey | Sequence[NestedKey] | None = None,
        scale: float = 1.0,
        score: Literal["state", "next_state"] = "next_state",
    ) -> None:
        super().__init__(in_keys=in_keys, out_keys=out_keys, scale=scale, score=score)
        if isinstance(power, bool) or not isinstance(power, (int, float)) or not power > 0:
            raise ValueError(f"power must be a positive number, got {power!r}.")
        self.grid = GridDiscretizer(low, high, bins)
        self.power = float(power)
        self.register_buffer("counts", torch.ones(self.grid.num_cells, dtype=torch.float64))

    def observe(self, x: torch.Tensor) -> None:
        x = check_features(x, self.grid.in_features, "states")
        ids = self.grid(x.to(self.counts.device)).reshape(-1)
        self.counts.index_add_(0, ids, torch.ones_like(ids, dtype=self.counts.dtype))

    def bonus(self, x: torch.Tensor) -> torch.Tensor:
        x = check_features(x, self.grid.in_features, "states")
        count = self.counts[self.grid(x.to(self.counts.device))]
        return count.pow(-self.power).to(x.device, torch.float32)


class RNDBonusTransform(StateBonusTransform):
    """Random network distillation bonus: ``scale * clip(err(s) / running_std, 0, clip)`` with
    ``err(s) = mean((predictor(s) - target(s))**2)``.

    Unlike torchrl's ``RNDTransform``, which only scores online steps, this works in every placement (the VICE + RND
    baseline scores replay-buffer batches at training time, as the authors). Train the predictor with torchrl's
    :class:`~torchrl.objectives.RNDLoss` on the *same module objects* (see
    :class:`~torchrl_mural.training.RNDTrainer`, which also refreshes the normaliser).

    Deviation from the authors' code (notes §3.3): their running std is an EMA of the std of the *already
    normalised* bonus, a feedback loop with no clear fixed point; ours is an EMA (rate ``momentum``) of the std of
    the raw errors on training batches (:meth:`update_normalizer`), so ``err / running_std`` is a z-like scale.

    Args:
        target (nn.Module): a frozen random network ``[..., d] -> [..., k]`` (its parameters are set to
            ``requires_grad=False``).
        predictor (nn.Module): the trained network of the same output size.

    Keyword Args:
        momentum (float): EMA rate of the normaliser, in (0, 1]. Defaults to ``0.01``.
        clip (float): upper clip of the normalised error. Defaults to ``1000.0`` (authors).
        in_keys, out_keys, scale, score: see :class:`StateBonusTransform` (``score`` defaults to ``"state"``: the
            authors score ``s_t`` of the SAC batch).

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> t = RNDBonusTransform(nn.Linear(2, 16), nn.Linear(2, 16))
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), batch_size=8)
        >>> _ = rb.append_transform(t)
        >>> _ = rb.extend(PointMazeEnv("zigzag", batch_size=[4]).rollout(5).reshape(-1))
        >>> bool((rb.sample()["next", "reward"] >= 0).all())
        True
    """

    def __init__(
        self,
        target: nn.Module,
        predictor: nn.Module,
        *,
        momentum: float = 0.01,
        clip: float = 1000.0,
        in_keys: NestedKey | Sequence[NestedKey] | None = None,
        out_keys: NestedKey | Sequence[NestedKey] | None = None,
        scale: float = 1.0,
        score: Literal["state", "next_state"] = "state",
    ) -> None:
        super().__init__(in_keys=in_keys, out_keys=out_keys, scale=scale, score=score)
        if not isinstance(target, nn.Module) or not isinstance(predictor, nn.Module):
            raise TypeError("target and predictor must be nn.Modules.")
        if not (isinstance(momentum, (int, float)) and 0.0 < momentum <= 1.0):
            raise ValueError(f"momentum must be in (0, 1], got {momentum!r}.")
        if not (isinstance(clip, (int, float)) and clip > 0):
            raise ValueError(f"clip must be > 0, got {clip!r}.")
        self.target = target.requires_grad_(False)
        self.predictor = predictor
        self.momentum = float(momentum)
        self.clip = float(clip)
        self.register_buffer("running_std", torch.ones(()))

    def error(self, x: torch.Tensor) -> torch.Tensor:
        """The raw prediction error ``[...]`` of states ``[..., d]`` (differentiable in the predictor)."""
        width = _input_width(self.target)
        if width is not None and (x.ndim == 0 or x.shape[-1] != width):
            raise ValueError(
                f"{type(self).__name__}: the states from in_keys {self.in_keys} have shape {tuple(x.shape)}, but "
                f"the target and predictor networks take [..., {width}]."
            )
        return (self.predictor(x) - self.target(x)).pow(2).mean(-1)

    def bonus(self, x: torch.Tensor) -> torch.Tensor:
        return (self.error(x) / self.running_std).clamp(0.0, self.clip)

    @torch.no_grad()
    def update_normalizer(self, x: torch.Tensor) -> None:
        """Move the running std towards the std of the raw errors on ``x`` ``[n, d]`` (n >= 2)."""
        err = self.error(x).reshape(-1)
        if err.numel() < 2:
            return
        std = err.std().clamp_min(1e-6)
        self.running_std.mul_(1.0 - self.momentum).add_(self.momentum * std)
