"""ClassifierRewardTransform / MetaNMLRewardTransform: env, collector-postproc and replay-buffer placements."""

from __future__ import annotations

import math

import pytest
import torch
from _reward_helpers import ConstantClassifier, SACLearner, SumSigmoidClassifier
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.data.replay_buffers import SamplerWithoutReplacement
from torchrl.envs import Compose, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.nml import MetaNML, MLEClassifier
from torchrl_mural.transforms import ClassifierRewardTransform, MetaNMLRewardTransform

N_ENVS = 4


def _mle(in_features: int = 2, seed: int = 0) -> MLEClassifier:
    torch.manual_seed(seed)
    clf = MLEClassifier(in_features, hidden_sizes=(16,))
    # Larger output weights than the default init, so the reward clearly varies over the maze.
    with torch.no_grad():
        clf.net[-1].weight.mul_(4.0)
    return clf


def _maze(**kwargs) -> PointMazeEnv:
    return PointMazeEnv("zigzag", batch_size=[N_ENVS], seed=0, **kwargs)


def _p(clf, x):
    with torch.no_grad():
        return clf.p_success(x).unsqueeze(-1)


def _random_rollout(env, steps=6):
    torch.manual_seed(1)
    with torch.no_grad():
        return env.rollout(steps, break_when_any_done=False)


# ----------------------------------------------------------------------------------------------- specs (env)
@pytest.mark.parametrize("out_key", ["reward", "mural_reward", ("mural", "reward")])
def test_check_env_specs(out_key):
    env = TransformedEnv(_maze(), ClassifierRewardTransform(_mle(), out_keys=[out_key]))
    check_env_specs(env)
    # A new key goes to the observation spec: the env keeps a single reward key.
    assert env.reward_key == "reward"
    if out_key != "reward":
        assert out_key in env.full_observation_spec.keys(True, True)
        assert out_key not in env.full_reward_spec.keys(True, True)
    td = env.rollout(3)
    assert env.full_observation_spec.is_in(td[:, 0].get("next").select(*env.full_observation_spec.keys(True, True)))


def test_check_env_specs_in_compose_with_step_counter():
    env = TransformedEnv(
        _maze(max_episode_steps=200),
        Compose(StepCounter(5), ClassifierRewardTransform(_mle(), out_keys=["mural_reward"])),
    )
    check_env_specs(env)


# ----------------------------------------------------------------------------------------------- env placement
@pytest.mark.parametrize("reward_type", ["prob", "log_prob", "logit"])
def test_env_scores_s_t(reward_type):
    clf = _mle()
    env = TransformedEnv(_maze(), ClassifierRewardTransform(clf, out_keys=["r"], reward_type=reward_type, scale=2.0))
    td = _random_rollout(env)
    got = td["next", "r"]
    assert got.shape == (N_ENVS, 6, 1) and got.dtype == torch.float32
    s_t = td["observation"]
    with torch.no_grad():
        expected = {"prob": clf.p_success(s_t), "log_prob": clf.p_success(s_t).log(), "logit": clf.logit(s_t)}
    torch.testing.assert_close(got, 2.0 * expected[reward_type].unsqueeze(-1))
    # The env's own sparse reward is untouched.
    assert torch.equal(td["next", "reward"], td["next", "success"].float())


def test_env_score_next_state():
    clf = _mle()
    env = TransformedEnv(_maze(), ClassifierRewardTransform(clf, out_keys=["r"], score="next_state"))
    td = _random_rollout(env)
    torch.testing.assert_close(td["next", "r"], _p(clf, td["next", "observation"]))
    # The two scores differ on this data, so the test above cannot pass by scoring s_t.
    assert not torch.allclose(td["next", "r"], _p(clf, td["observation"]))


def test_env_overwrites_reward_and_trains_sac():
    clf = _mle()
    env = TransformedEnv(_maze(), ClassifierRewardTransform(clf))  # out_keys=["reward"]
    learner = SACLearner(2, env.action_spec_unbatched)
    with torch.no_grad():
        td = env.rollout(6, learner.actor, break_when_any_done=False)
    torch.testing.assert_close(td["next", "reward"], _p(clf, td["observation"]))
    losses = learner.train(td)
    assert all(math.isfinite(x) for x in losses)
    # SAC's gradients never reach the classifier.
    assert all(p.grad is None for p in clf.parameters())


def test_reset_writes_zero_placeholder_for_new_key():
    env = TransformedEnv(_maze(), ClassifierRewardTransform(_mle(), out_keys=["mural_reward"]))
    td = env.reset()
    assert torch.equal(td["mural_reward"], torch.zeros(N_ENVS, 1))


# ----------------------------------------------------------------------------------------------- postproc
def test_collector_postproc_and_sac():
    clf = _mle()
    env = _maze()
    learner = SACLearner(2, env.action_spec_unbatched, reward_key="mural_reward")
    t = ClassifierRewardTransform(clf, out_keys=["mural_reward"])
    collector = Collector(
        env,
        learner.actor,
        frames_per_batch=N_ENVS * 8,
        total_frames=N_ENVS * 16,
        postproc=t,
        auto_register_policy_transforms=False,
    )
    try:
        for i, batch in enumerate(collector):
            assert batch.batch_size == (N_ENVS, 8)
            torch.testing.assert_close(batch["next", "mural_reward"], _p(clf, batch["observation"]))
            losses = learner.train(batch)
            assert all(math.isfinite(x) for x in losses)
            collector.update_policy_weights_()
        assert i == 1
    finally:
        collector.shutdown()
    assert all(p.grad is None for p in clf.parameters())


# ----------------------------------------------------------------------------------------------- replay buffer
def _rb(transform, size=64, batch_size=16):
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(size), batch_size=batch_size, prefetch=None)
    rb.append_transform(transform)
    return rb


def test_rb_relabels_with_current_classifier_and_trains_sac():
    clf = _mle()
    env = _maze()
    data = _random_rollout(env).reshape(-1)
    data["next", "mural_reward"] = torch.zeros(data.shape[0], 1)  # labels of an "old" classifier
    rb = _rb(ClassifierRewardTransform(clf, out_keys=["mural_reward"]))
    rb.extend(data)
    sample = rb.sample()
    torch.testing.assert_close(sample["next", "mural_reward"], _p(clf, sample["observation"]))
    assert not torch.equal(sample["next", "mural_reward"], torch.zeros_like(sample["next", "mural_reward"]))
    # A change of the classifier's weights changes the sampled rewards...
    before = _p(clf, data["observation"])
    with torch.no_grad():
        clf.net[-1].bias.add_(3.0)
    after = _p(clf, data["observation"])
    assert (after - before).abs().min() > 1e-3
    sample = rb.sample()
    torch.testing.assert_close(sample["next", "mural_reward"], after[sample["index"]])
    # ...while the storage keeps the old values.
    stored = rb.storage.get(torch.arange(len(rb)))
    assert torch.equal(stored["next", "mural_reward"], torch.zeros(len(rb), 1))

    learner = SACLearner(2, env.action_spec_unbatched, reward_key="mural_reward")
    losses = learner.train(rb.sample())
    assert all(math.isfinite(x) for x in losses)
    assert all(p.grad is None for p in clf.parameters())


def test_plain_replay_buffer_placement():
    clf = _mle()
    data = _random_rollout(_maze()).reshape(-1)
    rb = ReplayBuffer(storage=LazyTensorStorage(64), batch_size=8)
    rb.append_transform(ClassifierRewardTransform(clf, score="next_state"))
    rb.extend(data)
    sample = rb.sample()
    torch.testing.assert_close(sample["next", "reward"], _p(clf, sample["next", "observation"]))


def test_three_placements_agree():
    clf = _mle()
    env_t = ClassifierRewardTransform(clf, out_keys=["mural_reward"])
    data = _random_rollout(TransformedEnv(_maze(), env_t))
    env_rewards = data["next", "mural_reward"].clone()
    unlabelled = data.exclude(("next", "mural_reward"))

    post = env_t.clone()(unlabelled.clone())["next", "mural_reward"]
    torch.testing.assert_close(post, env_rewards, rtol=0, atol=0)

    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(64), sampler=SamplerWithoutReplacement(), batch_size=N_ENVS * 6, prefetch=None
    )
    rb.append_transform(env_t.clone())
    rb.extend(unlabelled.reshape(-1))
    sample = rb.sample()
    # Up to float32 rounding: the buffer scores 24 states in one batch, the env N_ENVS per step, and a matmul of
    # another shape may take another kernel (1 ulp apart on an AVX2 host, bit-equal on an AVX-512 one).
    torch.testing.assert_close(
        sample["next", "mural_reward"], env_rewards.reshape(-1, 1)[sample["index"]], rtol=1e-6, atol=1e-7
    )


# ----------------------------------------------------------------------------------------------- clone / sharing
def test_clone_shares_weights_between_env_and_buffer():
    clf = _mle()
    env_t = ClassifierRewardTransform(clf, out_keys=["mural_reward"])
    rb_t = env_t.clone()
    assert rb_t.classifier is clf
    for p, q in zip(env_t.parameters(), rb_t.parameters(), strict=True):
        assert p.data_ptr() == q.data_ptr()
    env = TransformedEnv(_maze(), env_t)
    rb = _rb(rb_t)  # one parent each: no "parent already set" error
    data = _random_rollout(env)
    rb.extend(data.reshape(-1))

    positives = torch.tensor([[3.5, 3.5]]).expand(32, 2)
    clf.fit(positives, data["observation"].reshape(-1, 2), num_steps=5)
    new = _random_rollout(env)
    torch.testing.assert_close(new["next", "mural_reward"], _p(clf, new["observation"]))
    sample = rb.sample()
    torch.testing.assert_close(sample["next", "mural_reward"], _p(clf, sample["observation"]))
    old = data["next", "mural_reward"].reshape(-1, 1)[sample["index"]]
    assert not torch.allclose(sample["next", "mural_reward"], old)


# ----------------------------------------------------------------------------------------------- no env, keys
@pytest.mark.parametrize("batch", [[], [4], [6, 4]])
@pytest.mark.parametrize("out_key", ["reward", ("agents", "reward")])
def test_transform_no_env(batch, out_key):
    clf = SumSigmoidClassifier(3)
    td = TensorDict(
        {"observation": torch.randn(*batch, 3), "next": {"observation": torch.randn(*batch, 3)}}, batch_size=batch
    )
    for score, src in (("state", td["observation"]), ("next_state", td["next", "observation"])):
        t = ClassifierRewardTransform(clf, out_keys=[out_key], score=score)
        out = t(td.clone())
        key = ("next", out_key) if isinstance(out_key, str) else ("next", *out_key)
        assert out[key].shape == (*batch, 1)
        torch.testing.assert_close(out[key], _p(clf, src))


def test_nested_and_multiple_in_keys():
    clf = SumSigmoidClassifier(3)
    td = TensorDict(
        {
            "agent": {"pos": torch.randn(5, 2)},
            "goal_dist": torch.randn(5),
            "next": {"agent": {"pos": torch.randn(5, 2)}, "goal_dist": torch.randn(5)},
        },
        batch_size=[5],
    )
    t = ClassifierRewardTransform(clf, in_keys=[("agent", "pos"), "goal_dist"], out_keys=[("agent", "r")])
    out = t(td)
    x = torch.cat([td["agent", "pos"], td["goal_dist"].unsqueeze(-1)], -1)
    torch.testing.assert_close(out["next", "agent", "r"], _p(clf, x))


def test_nested_keys_on_env():
    from torchrl.testing.mocking_classes import NestedCountingEnv

    base = NestedCountingEnv(nest_obs_action=True, nest_done=False, nest_reward=False, nested_dim=3, batch_size=(2,))
    clf = SumSigmoidClassifier(1)
    env = base.append_transform(
        ClassifierRewardTransform(clf, in_keys=[("data", "states")], out_keys=[("data", "mural_reward")])
    )
    check_env_specs(env)
    td = env.rollout(3)
    assert td["next", "data", "mural_reward"].shape == (2, 3, 3, 1)
    torch.testing.assert_close(td["next", "data", "mural_reward"], _p(clf, td["data", "states"]))


def test_subset_of_keys_on_maze():
    # The classifier sees the true position while the policy sees the (shuffled) observation.
    clf = _mle()
    env = TransformedEnv(
        _maze(shuffled_grid=True), ClassifierRewardTransform(clf, in_keys=["position"], out_keys=["r"])
    )
    check_env_specs(env)
    td = _random_rollout(env)
    torch.testing.assert_close(td["next", "r"], _p(clf, td["position"]))


# ----------------------------------------------------------------------------------------------- reward types
def test_logit_fallback_and_eps():
    x = torch.randn(7, 2)
    clf = SumSigmoidClassifier(2)
    logit = ClassifierRewardTransform(clf, reward_type="logit").reward(x)
    torch.testing.assert_close(logit, (0.7 * x.sum(-1) - 0.2).unsqueeze(-1), atol=1e-4, rtol=1e-4)
    for value in (0.0, 1.0):
        for kind in ("log_prob", "logit"):
            r = ClassifierRewardTransform(ConstantClassifier(2, value), reward_type=kind, eps=1e-3).reward(x)
            assert torch.isfinite(r).all()
    r = ClassifierRewardTransform(ConstantClassifier(2, 0.0), reward_type="log_prob", eps=1e-3).reward(x)
    torch.testing.assert_close(r, torch.full((7, 1), math.log(1e-3)))


def test_shift_is_added_before_the_scale():
    x = torch.randn(9, 2)
    clf = SumSigmoidClassifier(2)
    p = clf.p_success(x).detach().unsqueeze(-1)
    r = ClassifierRewardTransform(clf, shift=-1.0, scale=10.0).reward(x)
    torch.testing.assert_close(r, 10.0 * (p - 1.0))
    assert bool((r <= 0).all())  # prob rewards shifted by -1 are never positive: an optimistic zero-init critic
    r = ClassifierRewardTransform(clf, reward_type="log_prob", shift=0.5).reward(x)
    torch.testing.assert_close(r, p.log() + 0.5)


def test_no_grad_leak():
    clf = SumSigmoidClassifier(2)
    assert all(p.requires_grad for p in clf.parameters())
    obs = torch.randn(5, 2, requires_grad=True)
    td = TensorDict({"observation": obs, "next": {"observation": obs * 2}}, batch_size=[5])
    for kind in ("prob", "log_prob", "logit"):
        out = ClassifierRewardTransform(clf, reward_type=kind)(td)
        assert not out["next", "reward"].requires_grad
        assert out["next", "reward"].grad_fn is None


# ----------------------------------------------------------------------------------------------- bad arguments
@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"reward_type": "probability"}, "reward_type"),
        ({"score": "s_t"}, "score"),
        ({"scale": float("nan")}, "scale"),
        ({"scale": "1"}, "scale"),
        ({"shift": float("inf")}, "shift"),
        ({"eps": 0.0}, "eps"),
        ({"eps": 0.5}, "eps"),
        ({"in_keys": []}, "in_keys"),
        ({"in_keys": [("next", "observation")]}, "in_keys"),
        ({"out_keys": ["a", "b"]}, "out_keys"),
        ({"out_keys": [("next", "reward")]}, "out_keys"),
    ],
)
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ClassifierRewardTransform(_mle(), **kwargs)


def test_bad_classifier_and_inputs():
    with pytest.raises(TypeError, match="classifier"):
        ClassifierRewardTransform(torch.nn.Linear(2, 1))
    with pytest.raises(TypeError, match="MetaNML"):
        MetaNMLRewardTransform(_mle())
    t = ClassifierRewardTransform(_mle())
    with pytest.raises(KeyError, match="next"):
        t(TensorDict({"observation": torch.zeros(3, 2)}, batch_size=[3]))
    with pytest.raises(KeyError, match="position"):
        ClassifierRewardTransform(_mle(), in_keys=["position"])(
            TensorDict({"observation": torch.zeros(3, 2), "next": {}}, batch_size=[3])
        )
    with pytest.raises(ValueError, match=r"\[\.\.\., 2\]"):
        t.reward(torch.zeros(3, 5))  # wrong feature dimension, caught by the classifier's check


# ----------------------------------------------------------------------------------------------- MetaNML
def _meta_nml(**kwargs) -> MetaNML:
    torch.manual_seed(0)
    return MetaNML(2, hidden_sizes=(32, 32), adaptation_mode="full", **kwargs)


def test_meta_nml_three_placements_and_sac():
    meta = _meta_nml()
    base = _maze()
    env_t = MetaNMLRewardTransform(meta, out_keys=["mural_reward"])
    assert env_t.reward_type == "prob" and env_t.score == "state"
    env = TransformedEnv(base, env_t)
    check_env_specs(env)
    visited = _random_rollout(env)
    meta.fit(base.goal_examples(64), visited["observation"].reshape(-1, 2), num_steps=2)
    meta.zero_grad(set_to_none=True)  # fit's own meta-gradients; below we check that SAC adds none

    learner = SACLearner(2, base.action_spec_unbatched, reward_key="mural_reward")
    with torch.no_grad():
        td = env.rollout(6, learner.actor, break_when_any_done=False)
    r = td["next", "mural_reward"]
    torch.testing.assert_close(r, _p(meta, td["observation"]))
    assert ((r > 0) & (r < 1)).all()
    assert all(math.isfinite(x) for x in learner.train(td))

    unlabelled = td.exclude(("next", "mural_reward"))
    torch.testing.assert_close(env_t.clone()(unlabelled.clone())["next", "mural_reward"], r)
    rb = _rb(env_t.clone(), batch_size=12)
    rb.extend(unlabelled.reshape(-1))
    sample = rb.sample()
    torch.testing.assert_close(sample["next", "mural_reward"], r.reshape(-1, 1)[sample["index"]])
    assert all(math.isfinite(x) for x in learner.train(sample))
    assert all(p.grad is None for p in meta.parameters())


def test_meta_nml_one_batched_query_per_call():
    meta = _meta_nml()
    calls = []
    original = meta.p_success

    def counting(x):
        calls.append(tuple(x.shape))
        return original(x)

    meta.p_success = counting
    t = MetaNMLRewardTransform(meta)
    td = TensorDict(
        {"observation": torch.randn(6, 4, 2), "next": {"observation": torch.randn(6, 4, 2)}}, batch_size=[6, 4]
    )
    t(td)
    assert calls == [(6, 4, 2)]
    env = TransformedEnv(_maze(), MetaNMLRewardTransform(meta, out_keys=["mural_reward"]))
    calls.clear()
    env.rollout(3)
    assert calls == [(N_ENVS, 2)] * 3


def test_handmade_pipeline_on_another_env():
    """A user's own pipeline: a torchrl env that is not ours, one transform, one classifier fit, SAC steps."""
    gym = pytest.importorskip("gymnasium")
    from torchrl.envs import GymEnv

    del gym
    clf = MLEClassifier(3, hidden_sizes=(16,))
    env = GymEnv("Pendulum-v1").append_transform(ClassifierRewardTransform(clf, out_keys=["success_reward"]))
    check_env_specs(env)
    learner = SACLearner(3, env.action_spec_unbatched, reward_key="success_reward")
    with torch.no_grad():
        visited = env.rollout(32, learner.actor)
    upright = torch.tensor([[1.0, 0.0, 0.0]]).expand(32, 3)
    clf.fit(upright, visited["observation"], num_steps=5)  # the one training call
    with torch.no_grad():
        td = env.rollout(16, learner.actor)
    torch.testing.assert_close(td["next", "success_reward"], _p(clf, td["observation"]))
    assert all(math.isfinite(x) for x in learner.train(td))


if __name__ == "__main__":
    pytest.main([__file__, "-q"])
