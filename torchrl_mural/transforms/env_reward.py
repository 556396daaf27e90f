"""Keep the env's own reward next to a learned one, and add it back after the learned reward is written."""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase, Transform

__all__ = ["AddEnvRewardTransform", "KeepEnvRewardTransform"]


class _TransitionTransform(Transform):
    """A transform of collected transitions that refuses to sit on an env (directly, in a Compose or appended)."""

    def set_container(self, container) -> None:
        _refuse_env(self, container)
        super().set_container(container)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        # Only an env calls _step: reached inside a Compose or through append_transform, where set_container sees
        # the Compose and not the env.
        _refuse_env(self, self.parent)
        return next_tensordict

    def relabel(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Rewrite stored transitions as :meth:`forward` does (it has no side effects), like every reward
        transform's ``relabel`` (``baseline.reward_placement=refresh``)."""
        return self.forward(tensordict)


class KeepEnvRewardTransform(_TransitionTransform):
    """Copy ``("next", "reward")`` to ``("next", out_key)`` on collected transitions (a collector postproc).

    Learned-reward transforms overwrite ``("next", "reward")``; put this one before them to keep what the env itself
    paid (e.g. the hidden sparse rewards of the double-sided maze, appendix A.5.2), for logging and for
    :class:`AddEnvRewardTransform`. The copy is stored with the transition, so relabelling the buffer later still
    sees it.

    Keyword Args:
        out_key (NestedKey, optional): where the copy goes, under ``"next"``. Defaults to ``"env_reward"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"next": {"reward": torch.ones(3, 1)}}, batch_size=[3])
        >>> KeepEnvRewardTransform()(td)["next", "env_reward"].sum().item()
        3.0
    """

    def __init__(self, *, out_key: NestedKey = "env_reward") -> None:
        super().__init__(in_keys=[("next", "reward")], out_keys=[("next", out_key)])

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.out_keys[0], tensordict.get(self.in_keys[0]).clone())
        return tensordict


class AddEnvRewardTransform(_TransitionTransform):
    """Add the env's own reward, kept by :class:`KeepEnvRewardTransform`, to the learned ``("next", "reward")``.

    Put it after the learned reward and its bonuses; it works wherever they do on transitions (collector postproc,
    replay-buffer relabelling, ``relabel_storage``) and is idempotent across relabelling because it reads the
    stored copy, never the running sum.

    Keyword Args:
        in_key (NestedKey, optional): the kept env reward, under ``"next"``. Defaults to ``"env_reward"``.
        scale (float, optional): multiplies the env reward. Defaults to ``1.0``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"next": {"reward": torch.full((2, 1), 0.25), "env_reward": torch.ones(2, 1)}}, [2])
        >>> AddEnvRewardTransform()(td)["next", "reward"].tolist()
        [[1.25], [1.25]]
    """

    def __init__(self, *, in_key: NestedKey = "env_reward", scale: float = 1.0) -> None:
        if isinstance(scale, bool) or not isinstance(scale, (int, float)):
            raise ValueError(f"scale must be a number, got {scale!r}.")
        super().__init__(in_keys=[("next", in_key)], out_keys=[("next", "reward")])
        self.scale = float(scale)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        key = self.in_keys[0]
        if key not in tensordict.keys(True, True):
            raise KeyError(
                f"{type(self).__name__}: {key!r} is missing; keep the env reward first with KeepEnvRewardTransform "
                "(before the learned reward overwrites ('next', 'reward'))."
            )
        reward = tensordict.get(self.out_keys[0])
        tensordict.set(self.out_keys[0], reward + self.scale * tensordict.get(key).to(reward.dtype))
        return tensordict


def _refuse_env(transform: Transform, container) -> None:
    while isinstance(container, Transform):  # a Compose (or a transform) on the way up to the env, if any
        container = container.parent if container.parent is not None else container.container
        if container is None:
            return
    if isinstance(container, EnvBase):
        raise RuntimeError(
            f"{type(transform).__name__} works on collected transitions (collector postproc, replay buffer, a direct "
            "call), not on an env: there, write the learned reward to its own key (out_keys=[...]) and keep the "
            "env's reward as it is."
        )
