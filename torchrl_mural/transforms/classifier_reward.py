"""Reward transforms that score states with a success classifier, on an env, a collector or a replay buffer."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import torch
from tensordict.utils import NestedKey
from torch import nn

from torchrl_mural.nml.meta_nml import MetaNML
from torchrl_mural.transforms.state_reward import StateRewardTransform

__all__ = ["ClassifierRewardTransform", "MetaNMLRewardTransform"]

_REWARD_TYPES = ("prob", "log_prob", "logit")


class ClassifierRewardTransform(StateRewardTransform):
    """Write a success classifier's reward ``r(s)`` on transitions, scoring ``s_t`` (the authors' choice) or ``s_t+1``.

    MURAL (Li et al., 2021, https://arxiv.org/abs/2107.07184) and VICE reward a state by the success probability a
    classifier trained on success examples assigns to it. This transform computes that reward, under
    :func:`torch.no_grad`, from any :class:`~torchrl_mural.nml.base.SuccessClassifier` (``p_success(x)`` maps
    ``[..., d]`` to ``[...]`` in (0, 1)) and writes it as a float32 ``[..., 1]`` entry ``("next", out_key)``:

    * ``reward_type="prob"``: ``scale * (p(s) + shift)`` (MURAL);
    * ``reward_type="log_prob"``: ``scale * (log(max(p(s), eps)) + shift)``;
    * ``reward_type="logit"``: ``scale * (classifier.logit(s) + shift)`` if the classifier has a ``logit`` method
      (VICE's reward), else ``scale * (log p - log(1 - p) + shift)`` with ``p`` clipped to ``[eps, 1 - eps]``.

    ``shift`` (default 0) is a constant added to every reward. Where episodes never terminate (time limits are
    truncations, bootstrapped through) it changes no optimal policy, only the optimisation: with ``prob`` rewards
    and ``shift=-1`` every reward is <= 0, so the zero-initialised critic is *optimistic* about states it has not
    yet learned a value for, instead of pessimistic (the paper's (0, 1) rewards). Do not shift rewards of tasks that
    terminate: there a constant changes which policy is optimal.

    The scored state ``s`` is the concatenation (last dim) of the ``in_keys`` entries, so the classifier may see other
    keys than the policy (e.g. only an object position). ``score="state"`` (default) scores ``s_t``, the state the
    action was taken from, as the authors' sampler does (``get_reward(s_t)``); ``score="next_state"`` scores
    ``s_t+1``.

    Three placements, all giving the same rewards for the same transitions and classifier:

    * **env** (:class:`~torchrl.envs.TransformedEnv` or ``env.append_transform``): the work is in :meth:`_step`, which
      reads ``s_t`` from the root td and ``s_t+1`` from the step's output. The reward is frozen at collection time with
      the classifier of that moment (the authors' stale rewards).
    * **collector postproc** (``Collector(..., postproc=t)``) and any direct call ``t(td)`` on transitions:
      :meth:`forward` reads ``s_t`` from the root ``in_keys`` and ``s_t+1`` from ``("next", in_key)``, and writes
      ``("next", out_key)``.
    * **replay buffer** (``rb.append_transform(t)``): sampled batches are relabelled by :meth:`forward` with the
      *current* classifier (VICE's recomputed rewards); the storage is never rewritten. Build the buffer with
      ``prefetch=None``: a prefetching buffer samples (and so scores) on background threads, ahead of time, giving
      rewards of a stale classifier that race with its in-place optimizer steps. Do not use ``invert=True``.

    Specs: overwriting an existing key (``"reward"``, or any key already in the env's specs) changes no spec. A new
    out key is registered as an ``Unbounded`` float32 leaf in the **observation** spec (like ``RewardSum``), not in
    the reward spec, because a second reward key would make ``env.reward_key`` raise; :meth:`_reset` then writes zeros
    at the root. Point a loss at it with ``loss.set_keys(reward=out_key)``.

    A transform has one parent: use :meth:`clone` (a shallow copy that shares the classifier's weights) to put the
    same classifier on an env and on a buffer. Training the classifier (``classifier.fit(...)``) is immediately seen
    by every clone.

    Args:
        classifier (nn.Module): a success classifier with ``p_success(x) -> [...]`` probabilities in (0, 1); a
            ``logit(x)`` method is used for ``reward_type="logit"`` when present.

    Keyword Args:
        in_keys (NestedKey or list of NestedKey, optional): keys concatenated on the last dim into the scored state.
            Relative to one step (no ``"next"`` prefix). Defaults to ``["observation"]``.
        out_keys (NestedKey or list of one NestedKey, optional): the reward key, written under ``"next"``.
            Defaults to ``["reward"]``.
        reward_type (str, optional): ``"prob"``, ``"log_prob"`` or ``"logit"``. Defaults to ``"prob"``.
        score (str, optional): ``"state"`` (s_t) or ``"next_state"`` (s_t+1). Defaults to ``"state"``.
        scale (float, optional): multiplies the reward. Defaults to ``1.0``.
        shift (float, optional): added to the reward before the scale. Defaults to ``0.0``.
        eps (float, optional): clipping of ``p`` in the log rewards, in (0, 0.5). Defaults to ``1e-6``.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> from torchrl_mural.nml import MLEClassifier
        >>> from torchrl_mural.transforms import ClassifierRewardTransform
        >>> classifier = MLEClassifier(2, hidden_sizes=(32,))
        >>> env = TransformedEnv(PointMazeEnv("zigzag", batch_size=[4]),
        ...                      ClassifierRewardTransform(classifier, out_keys=["learned_reward"]))
        >>> check_env_specs(env)
        >>> td = env.rollout(5)
        >>> td["next", "learned_reward"].shape
        torch.Size([4, 5, 1])
        >>> bool(torch.allclose(td["next", "learned_reward"][..., 0], classifier.p_success(td["observation"])))
        True

        The same classifier relabelling replay-buffer samples (a shallow clone shares the weights):

        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), batch_size=8, prefetch=None)
        >>> _ = rb.append_transform(env.transform.clone())
        >>> _ = rb.extend(td.reshape(-1))
        >>> rb.sample()["next", "learned_reward"].shape
        torch.Size([8, 1])

        A user's own TorchRL pipeline (here Pendulum): one transform, one classifier training call, and the loss
        reads the learned reward.

        >>> from torchrl.envs import GymEnv
        >>> from torchrl.objectives import SACLoss
        >>> clf = MLEClassifier(3, hidden_sizes=(32,))
        >>> pendulum = GymEnv("Pendulum-v1").append_transform(  # returns a TransformedEnv
        ...     ClassifierRewardTransform(clf, out_keys=["success_reward"]))
        >>> upright = torch.tensor([[1.0, 0.0, 0.0]]).expand(64, 3)      # cos, sin, angular velocity
        >>> visited = pendulum.rollout(64)["observation"]
        >>> _ = clf.fit(upright, visited, num_steps=10)                    # the one training call
        >>> data = pendulum.rollout(16)
        >>> data["next", "success_reward"].shape
        torch.Size([16, 1])
        >>> # loss = SACLoss(actor, qvalue); loss.set_keys(reward="success_reward")
    """

    def __init__(
        self,
        classifier: nn.Module,
        *,
        in_keys: NestedKey | Sequence[NestedKey] | None = None,
        out_keys: NestedKey | Sequence[NestedKey] | None = None,
        reward_type: Literal["prob", "log_prob", "logit"] = "prob",
        score: Literal["state", "next_state"] = "state",
        scale: float = 1.0,
        shift: float = 0.0,
        eps: float = 1e-6,
    ) -> None:
        if not isinstance(classifier, nn.Module) or not callable(getattr(classifier, "p_success", None)):
            raise TypeError(
                "classifier must be an nn.Module with a p_success(x) method (a SuccessClassifier), "
                f"got {type(classifier).__name__}."
            )
        if reward_type not in _REWARD_TYPES:
            raise ValueError(f"reward_type must be one of {_REWARD_TYPES}, got {reward_type!r}.")
        if isinstance(shift, bool) or not isinstance(shift, (int, float)) or not math.isfinite(shift):
            raise ValueError(f"shift must be a finite number, got {shift!r}.")
        if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not 0.0 < eps < 0.5:
            raise ValueError(f"eps must be a number in (0, 0.5), got {eps!r}.")
        super().__init__(in_keys=in_keys, out_keys=out_keys, score=score, scale=scale)
        self.classifier = classifier
        self.reward_type = reward_type
        self.shift = float(shift)
        self.eps = float(eps)

    # ------------------------------------------------------------------ scoring
    def reward(self, x: torch.Tensor) -> torch.Tensor:
        """The reward ``[..., 1]`` (float32, no gradient) of states ``x`` of shape ``[..., d]``.

        Examples:
            >>> from torchrl_mural.nml import MLEClassifier
            >>> t = ClassifierRewardTransform(MLEClassifier(2, hidden_sizes=(8,)), reward_type="logit")
            >>> t.reward(torch.zeros(5, 2)).shape
            torch.Size([5, 1])
        """
        width = getattr(self.classifier, "in_features", None)
        if isinstance(width, int) and (x.ndim == 0 or x.shape[-1] != width):
            raise ValueError(
                f"{type(self).__name__}: the states from in_keys {self.in_keys} have shape {tuple(x.shape)}, but the "
                f"classifier ({type(self.classifier).__name__}) takes [..., {width}]."
            )
        with torch.no_grad():
            if self.reward_type == "logit" and callable(getattr(self.classifier, "logit", None)):
                r = self.classifier.logit(x)
            else:
                p = self.classifier.p_success(x)
                if self.reward_type == "prob":
                    r = p
                elif self.reward_type == "log_prob":
                    r = p.clamp_min(self.eps).log()
                else:
                    p = p.clamp(self.eps, 1.0 - self.eps)
                    r = p.log() - torch.log1p(-p)
            if r.shape != x.shape[:-1]:
                raise ValueError(
                    f"the classifier must map states [..., d] to rewards [...]: got {tuple(r.shape)} for inputs "
                    f"{tuple(x.shape)}."
                )
            r = r.to(torch.float32).unsqueeze(-1)
            if self.shift != 0.0:
                r = r + self.shift
            if self.scale != 1.0:
                r = r * self.scale
        return r.detach()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(classifier={type(self.classifier).__name__}, in_keys={self.in_keys}, "
            f"out_key={self.out_key!r}, reward_type={self.reward_type!r}, "
            f"score={self.score!r}, scale={self.scale}, shift={self.shift})"
        )


class MetaNMLRewardTransform(ClassifierRewardTransform):
    """The MURAL reward ``p_NML(success | s_t)`` of a :class:`~torchrl_mural.nml.MetaNML` classifier, on transitions.

    A :class:`ClassifierRewardTransform` that requires a ``MetaNML`` classifier and defaults to the authors' reward:
    ``reward_type="prob"`` and ``score="state"``, i.e. ``r_t = p_metaNML(success | s_t)`` with no log, clipping or
    scaling (notes §2). Every call scores the whole batch in one batched meta-NML query (no per-state loop; MetaNML
    chunks the queries internally only to bound memory), under :func:`torch.no_grad`. With MetaNML's default
    ``query_draw="fixed"`` the reward is a function of the state between two fits (the same in every call, batch
    and placement); ``query_draw="resample"`` redraws the adaptation sets on every call (sampling noise).

    All placements, specs and :meth:`clone` sharing behave as in :class:`ClassifierRewardTransform`.

    Args:
        classifier (MetaNML): the meta-NML success classifier.

    Keyword Args:
        in_keys (NestedKey or list of NestedKey, optional): scored keys, concatenated. Defaults to ``["observation"]``.
        out_keys (NestedKey or list of one NestedKey, optional): the reward key. Defaults to ``["reward"]``.
        reward_type (str, optional): ``"prob"``, ``"log_prob"`` or ``"logit"``. Defaults to ``"prob"``.
        score (str, optional): ``"state"`` or ``"next_state"``. Defaults to ``"state"``.
        scale (float, optional): multiplies the reward. Defaults to ``1.0``.
        shift (float, optional): added to the reward before the scale. Defaults to ``0.0``.
        eps (float, optional): clipping in the log rewards. Defaults to ``1e-6``.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> from torchrl_mural.nml import MetaNML
        >>> from torchrl_mural.transforms import MetaNMLRewardTransform
        >>> base = PointMazeEnv("zigzag", batch_size=[4])
        >>> meta_nml = MetaNML(2, hidden_sizes=(32, 32))
        >>> env = TransformedEnv(base, MetaNMLRewardTransform(meta_nml, out_keys=["mural_reward"]))
        >>> visited = env.rollout(20)  # 80 states: at least one adaptation set (64)
        >>> _ = meta_nml.fit(base.goal_examples(64), visited["observation"].reshape(-1, 2), num_steps=2)
        >>> td = env.rollout(10)
        >>> r = td["next", "mural_reward"]
        >>> r.shape, bool(((r > 0) & (r < 1)).all())
        (torch.Size([4, 10, 1]), True)
    """

    def __init__(
        self,
        classifier: MetaNML,
        *,
        in_keys: NestedKey | Sequence[NestedKey] | None = None,
        out_keys: NestedKey | Sequence[NestedKey] | None = None,
        reward_type: Literal["prob", "log_prob", "logit"] = "prob",
        score: Literal["state", "next_state"] = "state",
        scale: float = 1.0,
        shift: float = 0.0,
        eps: float = 1e-6,
    ) -> None:
        if not isinstance(classifier, MetaNML):
            raise TypeError(
                f"MetaNMLRewardTransform needs a MetaNML classifier, got {type(classifier).__name__}; use "
                "ClassifierRewardTransform for other success classifiers."
            )
        super().__init__(
            classifier,
            in_keys=in_keys,
            out_keys=out_keys,
            reward_type=reward_type,
            score=score,
            scale=scale,
            shift=shift,
            eps=eps,
        )
