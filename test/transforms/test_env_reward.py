"""KeepEnvRewardTransform / AddEnvRewardTransform: the env's own reward survives a learned reward."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, TransformedEnv

from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.nml import MLEClassifier
from torchrl_mural.transforms import AddEnvRewardTransform, ClassifierRewardTransform, KeepEnvRewardTransform


def _transitions(n=6):
    env = PointMazeEnv("double_sided", batch_size=[n], hidden_rewards=True)
    return env.rollout(5, break_when_any_done=False).reshape(-1)


def test_keep_then_learned_then_add_gives_learned_plus_env():
    data = _transitions()
    data["next", "reward"] = torch.rand_like(data["next", "reward"])  # any env reward, not only 0/1
    env_reward = data["next", "reward"].clone()
    clf = MLEClassifier(2, hidden_sizes=(8,))
    out = AddEnvRewardTransform(scale=2.0)(ClassifierRewardTransform(clf)(KeepEnvRewardTransform()(data)))
    with torch.no_grad():
        learned = clf.p_success(data["observation"]).unsqueeze(-1)
    torch.testing.assert_close(out["next", "reward"], learned + 2.0 * env_reward)
    torch.testing.assert_close(out["next", "env_reward"], env_reward)  # the copy is left as it was


def test_add_without_the_kept_reward_names_the_fix():
    td = TensorDict({"next": {"reward": torch.zeros(3, 1)}}, batch_size=[3])
    with pytest.raises(KeyError, match="KeepEnvRewardTransform"):
        AddEnvRewardTransform()(td)


@pytest.mark.parametrize("cls", [KeepEnvRewardTransform, AddEnvRewardTransform])
def test_not_an_env_transform(cls):
    with pytest.raises(RuntimeError, match="not on an env"):
        TransformedEnv(PointMazeEnv("zigzag", batch_size=[2]), cls())


@pytest.mark.parametrize("cls", [KeepEnvRewardTransform, AddEnvRewardTransform])
@pytest.mark.parametrize("how", ["compose", "append_transform"])
def test_not_an_env_transform_inside_a_compose_either(cls, how):
    # set_container sees the Compose there, not the env: the clear error must still come, not TorchRL's
    # "key ('next', 'env_reward') is unaccounted for".
    base = PointMazeEnv("zigzag", batch_size=[2])
    with pytest.raises(RuntimeError, match="not on an env"):
        if how == "compose":
            env = TransformedEnv(base, Compose(cls()))
        else:
            env = TransformedEnv(base)
            env.append_transform(cls())
        env.rollout(2)


def test_bad_scale():
    with pytest.raises(ValueError, match="scale"):
        AddEnvRewardTransform(scale="1")
