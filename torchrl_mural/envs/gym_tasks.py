"""Shared pieces of the MuJoCo goal tasks on gymnasium simulators (metaworld, gymnasium-robotics).

* :func:`require` imports an optional simulator package or raises an ImportError naming the ``mujoco-tasks`` extra;
* :class:`SparseSuccessReward` makes the env's own reward the success indicator (what ``baseline=sac_sparse``
  trains on), so that no simulator's shaped reward leaks into the comparison;
* :class:`GymTask` is a :class:`~torchrl_mural.envs.tasks.GoalTask` on a gymnasium env wrapped by TorchRL's
  :class:`~torchrl.envs.GymWrapper`: each task supplies a small ``gymnasium.Wrapper`` whose dict observation names
  the components (``"hand_pos"``, ``"puck_xy"``...) that :class:`~torchrl_mural.envs.tasks.GoalTaskTransform`
  concatenates into ``"observation"``.
"""

from __future__ import annotations

import importlib
from types import ModuleType

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, Transform, TransformedEnv

from torchrl_mural.envs.tasks import GoalTask

__all__ = ["EXTRA", "require", "SparseSuccessReward", "GymTask"]

EXTRA = "mujoco-tasks"


def require(module: str) -> ModuleType:
    """``importlib.import_module(module)``, or an ImportError that says which pip extra installs it.

    Examples:
        >>> require("mujoco").__name__
        'mujoco'
    """
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise ImportError(
            f"this task needs the optional package {module!r}: pip install 'torchrl_mural[{EXTRA}]' "
            f"(or pip install -e '.[{EXTRA}]' in the repository)."
        ) from err


class SparseSuccessReward(Transform):
    """Overwrite ``("next", "reward")`` with ``success`` as float (1 at the goal, else 0).

    Placed after :class:`~torchrl_mural.envs.tasks.GoalTaskTransform`. The learned rewards overwrite it again; only
    ``baseline=sac_sparse`` trains on it.

    Examples:
        >>> from torchrl_mural.envs.tasks import get_task
        >>> env = get_task("sawyer_push").make_env(1)
        >>> td = env.rollout(2)
        >>> bool((td["next", "reward"] == td["next", "success"].float()).all())
        True
    """

    def __init__(self) -> None:
        super().__init__(in_keys=["success"], out_keys=["reward"])

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get("reward")
        success = next_tensordict.get("success").to(reward.dtype)
        next_tensordict.set("reward", success.reshape(reward.shape))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset


class GymTask(GoalTask):
    """A goal task on a gymnasium env, through :class:`~torchrl.envs.GymWrapper`.

    Subclasses implement :meth:`_make_gym_env` (a gymnasium env with a ``Dict`` observation space holding
    ``observation_keys``), :meth:`distance`, :meth:`observation_distance` and :meth:`_goal_observations`.
    ``frame_skip`` repeats each action in the TorchRL wrapper (the control rate of the paper for the ant).
    ``classifier_key`` names the key the success classifier reads (``env.classifier_keys`` in conf) and the space of
    :meth:`goal_examples`: ``"observation"`` unless the classifier sees less than the policy.
    """

    frame_skip: int = 1
    classifier_key: str = "observation"

    def _make_gym_env(self, seed: int):
        raise NotImplementedError

    def _make_base(self, seed: int) -> EnvBase:
        from torchrl.envs import GymWrapper

        env = GymWrapper(self._make_gym_env(seed), frame_skip=self.frame_skip)
        env.set_seed(seed)
        return env

    def make_single_env(self, seed: int = 0) -> TransformedEnv:
        env = super().make_single_env(seed)
        env.append_transform(SparseSuccessReward())
        return env

    @staticmethod
    def _as_tensor(x) -> torch.Tensor:
        return torch.as_tensor(x, dtype=torch.float32)
