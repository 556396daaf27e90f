"""Every row of docs/bad-input.md: bad input to a public entry point gives a clear error naming the argument."""

from __future__ import annotations

import os
import pickle
import re
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import MissingConfigException
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, ParallelEnv, TransformedEnv

from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.modules import FourierFeatures
from torchrl_mural.nml import MetaNML, MLEClassifier, TabularCNML
from torchrl_mural.training import ClassifierTrainer
from torchrl_mural.transforms import (
    ClassifierRewardTransform,
    KeepEnvRewardTransform,
    MetaNMLRewardTransform,
    OracleDistanceRewardTransform,
    RNDBonusTransform,
)

REPO = Path(__file__).resolve().parents[1]

NAN = float("nan")


def _meta() -> MetaNML:
    return MetaNML(
        2,
        hidden_sizes=(8,),
        num_pool_positives=16,
        num_pool_negatives=16,
        num_query_points=4,
        adaptation_batch_size=8,
        outer_batch_size=8,
        tasks_per_step=2,
    )


def _fitted() -> MetaNML:
    m = _meta()
    return m.fit(torch.randn(10, 2) + 3, torch.randn(30, 2), num_steps=1)


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return compose("config", overrides=["preset=smoke", *overrides])


def _small_buffer(n):
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    rb.extend(TensorDict({"observation": torch.randn(n, 2)}, [n]))
    return rb


def _env_step(action):
    env = PointMazeEnv("zigzag", batch_size=[2])
    return env.step(env.reset().set("action", action))


_MLE = MLEClassifier(2, hidden_sizes=(4,))


def _maze_with_learned_reward():
    return TransformedEnv(PointMazeEnv("zigzag"), ClassifierRewardTransform(_MLE))


def _copy_from_another_process():
    copy = pickle.loads(pickle.dumps(ClassifierRewardTransform(_MLE)))
    copy._home_pid = os.getpid() + 1  # what a worker process holds: a transform built in its parent
    return copy


# id: (call, exception, message pattern). The ids are the rows of docs/bad-input.md.
CASES = {
    "obs-dim-classifier": (
        lambda: _fitted().p_success(torch.zeros(5, 3)),
        ValueError,
        r"x must have shape \[\.\.\., 2\]",
    ),
    "obs-dim-transform": (
        lambda: MetaNMLRewardTransform(_fitted()).reward(torch.zeros(5, 4)),
        ValueError,
        r"MetaNMLRewardTransform: the states from in_keys \['observation'\] have shape \(5, 4\), but the classifier "
        r"\(MetaNML\) takes \[\.\.\., 2\]",
    ),
    "obs-dim-env-placement": (
        lambda: TransformedEnv(
            PointMazeEnv("zigzag", batch_size=[2]), ClassifierRewardTransform(MLEClassifier(3), in_keys=["observation"])
        ).rollout(2),
        ValueError,
        r"ClassifierRewardTransform: the states from in_keys \['observation'\] have shape \(2, 2\), "
        r"but the classifier \(MLEClassifier\) takes \[\.\.\., 3\]",
    ),
    "rnd-input-width": (
        lambda: RNDBonusTransform(torch.nn.Linear(3, 4), torch.nn.Linear(3, 4))(
            PointMazeEnv("zigzag", batch_size=[2]).rollout(2)
        ),
        ValueError,
        r"RNDBonusTransform: the states from in_keys \['observation'\] have shape \(2, 2, 2\), but the "
        r"target and predictor networks take \[\.\.\., 3\]",
    ),
    "missing-nested-key": (
        lambda: ClassifierRewardTransform(MLEClassifier(2), in_keys=[("agent", "position")])(
            PointMazeEnv("zigzag", batch_size=[2]).rollout(2)
        ),
        KeyError,
        r"ClassifierRewardTransform: in_key \('agent', 'position'\) is missing from the tensordict with keys "
        r"\[.*\('next', 'observation'\)",
    ),
    "meta-nml-fit-one-positive": (
        lambda: _meta().fit(torch.zeros(1, 2), torch.randn(30, 2), num_steps=1),
        ValueError,
        r"MetaNML.fit needs at least 2 success examples, got positives of shape \(1, 2\)",
    ),
    "meta-nml-fit-few-negatives": (
        lambda: _meta().fit(torch.randn(10, 2), torch.randn(5, 2), num_steps=1),
        ValueError,
        r"MetaNML.fit got 5 negatives, fewer than adaptation_batch_size=8",
    ),
    "buffer-prefetch": (
        lambda: ClassifierTrainer(
            _meta(), torch.zeros(3, 2), TensorDictReplayBuffer(storage=LazyTensorStorage(10), batch_size=4, prefetch=2)
        ),
        ValueError,
        r"ClassifierTrainer: the replay buffer was built with prefetch=2; .* build it with prefetch=None",
    ),
    "goal-examples-shape": (
        lambda: _meta().fit(torch.zeros(5, 3), torch.zeros(5, 2), num_steps=1),
        ValueError,
        r"positives must have shape",
    ),
    "goal-examples-rank": (
        lambda: _meta().fit(torch.zeros(2, 5, 2), torch.zeros(5, 2), num_steps=1),
        ValueError,
        r"positives must have shape \[N, 2\]",
    ),
    "goal-examples-dtype": (
        lambda: _meta().fit(torch.zeros(5, 2, dtype=torch.bool), torch.zeros(5, 2), num_steps=1),
        TypeError,
        r"positives must be a real .* got dtype torch.bool",
    ),
    "goal-examples-device": (
        lambda: _meta().fit(torch.zeros(5, 2, device="meta"), torch.zeros(5, 2), num_steps=1),
        ValueError,
        r"positives is on meta but the classifier is on cpu",
    ),
    "goal-examples-nan": (
        lambda: _meta().fit(torch.full((5, 2), NAN), torch.zeros(5, 2), num_steps=1),
        ValueError,
        r"positives contains non-finite",
    ),
    "observations-inf": (
        lambda: _fitted().p_success(torch.tensor([[float("inf"), 0.0]])),
        ValueError,
        r"x contains non-finite",
    ),
    "trainer-success-examples-nan": (
        lambda: ClassifierTrainer(MLEClassifier(2, hidden_sizes=(4,)), torch.full((3, 2), NAN), _small_buffer(5)),
        ValueError,
        r"success_examples contains non-finite",
    ),
    "empty-positives": (
        lambda: MLEClassifier(2, hidden_sizes=(4,)).fit(torch.zeros(0, 2), torch.zeros(5, 2)),
        ValueError,
        r"positives is empty",
    ),
    "empty-negatives": (
        lambda: _meta().fit(torch.zeros(5, 2), torch.zeros(0, 2), num_steps=1),
        ValueError,
        r"negatives is empty",
    ),
    "empty-buffer": (
        lambda: ClassifierTrainer(
            _meta(), torch.zeros(3, 2), TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        ).step(0),
        RuntimeError,
        r"replay buffer is empty",
    ),
    "buffer-smaller-than-meta-batch": (
        lambda: ClassifierTrainer(_meta(), torch.zeros(3, 2), _small_buffer(5)).step(0),
        ValueError,
        r"holds 5 states, fewer than the 8 a fit of MetaNML needs",
    ),
    "labels-outside-0-1": (
        lambda: TabularCNML(num_states=4).update(torch.tensor([0, 1]), torch.tensor([0, 2])),
        ValueError,
        r"labels must be 0 or 1",
    ),
    "lambda-dist-nonpositive": (
        lambda: MetaNML(2, lambda_dist=0.0),
        ValueError,
        r"lambda_dist must be a finite number > 0",
    ),
    "hidden-sizes-empty": (lambda: MetaNML(2, hidden_sizes=()), ValueError, r"hidden_sizes must name at least one"),
    "config-unknown-env": (lambda: _cfg("env=moon_maze"), MissingConfigException, r"env.*moon_maze"),
    "config-unknown-baseline": (lambda: _cfg("baseline=magic"), MissingConfigException, r"baseline.*magic"),
    "config-unknown-layout": (lambda: PointMazeEnv("moon"), ValueError, r"Unknown maze layout 'moon'"),
    "reward-type": (
        lambda: ClassifierRewardTransform(MLEClassifier(2), reward_type="log"),
        ValueError,
        r"reward_type must be one of",
    ),
    "transform-not-a-classifier": (lambda: ClassifierRewardTransform(torch.nn.Linear(2, 1)), TypeError, r"p_success"),
    "env-action-shape": (lambda: _env_step(torch.zeros(2, 3)), ValueError, r"action must have shape \(2, 2\)"),
    "env-action-nan": (lambda: _env_step(torch.full((2, 2), NAN)), ValueError, r"action contains non-finite"),
    "bonus-states-nan": (
        lambda: RNDBonusTransform(torch.nn.Linear(2, 3), torch.nn.Linear(2, 3)).scaled_bonus(torch.full((4, 2), NAN)),
        ValueError,
        r"RNDBonusTransform: the states contain non-finite",
    ),
    "env-reward-transform-in-compose": (
        lambda: TransformedEnv(PointMazeEnv("zigzag", batch_size=[2]), Compose(KeepEnvRewardTransform())).rollout(2),
        RuntimeError,
        r"KeepEnvRewardTransform works on collected transitions .* not on an env",
    ),
    "fourier-input-width": (
        lambda: FourierFeatures(2, 4)(torch.zeros(3, 5)),
        ValueError,
        r"FourierFeatures expects inputs \[\.\.\., 2\], got shape \(3, 5\)",
    ),
    "oracle-missing-distance": (
        lambda: OracleDistanceRewardTransform(distance_key="goal_distance")(
            PointMazeEnv("zigzag", batch_size=[2]).rollout(2)
        ),
        KeyError,
        r"no 'goal_distance' entry",
    ),
    "parallel-env-worker": (
        lambda: ParallelEnv(2, _maze_with_learned_reward),
        RuntimeError,
        r"ClassifierRewardTransform cannot score inside a ParallelEnv worker",
    ),
    "copy-in-another-process": (
        lambda: _copy_from_another_process()(PointMazeEnv("zigzag", batch_size=[2]).rollout(2)),
        RuntimeError,
        r"cannot score inside process \d+ \(it was built in \d+\)",
    ),
    "meta-nml-trainable-encoder": (
        lambda: MetaNML(2, input_encoder=FourierFeatures(2, 4, learnable=True)),
        ValueError,
        r"input_encoder must be fixed \(no trainable parameters\)",
    ),
}


# Cases of the config-driven builders: the call takes the torchrl_mural.builders module.
SCRIPT_CASES = {
    "config-lambda-dist": (
        lambda u: u.make_classifier(_cfg("classifier.lambda_dist=-1"), PointMazeEnv("zigzag")),
        ValueError,
        r"lambda_dist must be a finite number > 0, got -1",
    ),
    "config-hidden-sizes-empty": (
        lambda u: u.make_classifier(_cfg("classifier.hidden_sizes=[]"), PointMazeEnv("zigzag")),
        ValueError,
        r"hidden_sizes must name at least one",
    ),
    "config-baseline-classifier-mismatch": (
        lambda u: u.make_reward_transforms(
            _cfg("baseline=ddl", "classifier=mle"), MLEClassifier(2), PointMazeEnv("zigzag"), goal_state=torch.zeros(2)
        ),
        ValueError,
        r"baseline=ddl needs classifier=dynamical_distance",
    ),
    "config-unknown-encoding": (
        lambda u: u.make_sac_agent(_cfg("network.encoding=rff"), PointMazeEnv("zigzag")),
        ValueError,
        r"network.encoding must be 'none' or 'fourier', got 'rff'",
    ),
    "config-classifier-learned-encoding": (
        lambda u: u.make_classifier(_cfg("+classifier.fourier.learnable=true"), PointMazeEnv("zigzag")),
        ValueError,
        r"classifier.fourier.learnable must be false",
    ),
    "config-unknown-classifier-key": (
        lambda u: u.make_classifier(_cfg("baseline=vice", "+classifier.lambda_dist=0.5"), PointMazeEnv("zigzag")),
        ValueError,
        r"classifier=mle does not take the key\(s\) \['lambda_dist'\]",
    ),
    "config-not-a-classifier": (
        lambda u: u.make_classifier(_cfg("baseline=ddl"), PointMazeEnv("zigzag")),
        ValueError,
        r"classifier=dynamical_distance is not a success classifier",
    ),
    "config-lean-sac-layer-norm": (
        lambda u: u.make_loss(_cfg("optim.loss=lean_sac", "network.critic_layer_norm=true"), None, None),
        ValueError,
        r"optim.loss=lean_sac stacks critics of nn.Linear and nn.ReLU layers only; with "
        r"network.critic_layer_norm=true use optim.loss=sac",
    ),
    "config-crossq-layer-norm": (
        lambda u: u.make_sac_agent(_cfg("optim.loss=crossq", "network.critic_layer_norm=true"), PointMazeEnv("zigzag")),
        ValueError,
        r"optim.loss=crossq normalises the critic with batch renormalisation; network.critic_layer_norm=true is for "
        r"optim.loss=sac",
    ),
    "config-crossq-policy-delay": (
        lambda u: u.policy_delay(_cfg("optim.loss=crossq", "optim.crossq.policy_delay=0")),
        ValueError,
        r"optim.crossq.policy_delay must be an int >= 1, got 0",
    ),
    "config-lean-sac-learnable-encoding": (
        lambda u: u.make_loss(
            _cfg("optim.loss=lean_sac", "network.encoding=fourier", "network.fourier.learnable=true"),
            *u.make_sac_agent(
                _cfg("network.encoding=fourier", "network.fourier.learnable=true"), PointMazeEnv("zigzag")
            ),
        ),
        ValueError,
        r"StackedQ shares the critic's encoder .* must have no trainable parameters; with a learnable encoding "
        r"\(network.fourier.learnable=true\) use optim.loss=sac",
    ),
    "config-unknown-task-learner-key": (
        lambda u: u.resolve_config(_cfg("+env.learner.sigma=8.0")),
        ValueError,
        r"env.learner has unknown keys \['sigma'\]; expected some of \['fourier_sigma', 'init_random_frames', "
        r"'oracle_reward_scale'\]",
    ),
    "config-unknown-task-option": (
        lambda u: u.make_task(_cfg("env=ant_maze", "+env.task_options.gear=30")),
        ValueError,
        r"task 'ant_maze' takes no option 'gear' \(env.task_options in conf\); its options: \['actuator_gear'\]",
    ),
    "config-task-options-not-a-mapping": (
        lambda u: u.make_task(_cfg("env=ant_maze", "env.task_options=30")),
        ValueError,
        r"env.task_options must be a mapping of the task's keyword arguments \(e.g. \{actuator_gear: 30\}\), got 30",
    ),
    "config-ant-gear": (
        lambda u: u.make_task(_cfg("env=ant_maze", "env.task_options.actuator_gear=0")),
        ValueError,
        r"actuator_gear must be a finite number > 0 \(the authors' 30\), got 0",
    ),
    "config-bad-init-random-frames": (
        lambda u: u.resolve_config(_cfg("collector.init_random_frames=auto", "+env.learner.init_random_frames=2.5")),
        ValueError,
        r"collector.init_random_frames must be 'auto' or a whole number of env steps >= 0 \(env.learner."
        r"init_random_frames where the config says auto\), got 2.5",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_gives_a_clear_error(case):
    call, exc, pattern = CASES[case]
    with pytest.raises(exc, match=pattern):
        call()


@pytest.mark.parametrize("case", sorted(SCRIPT_CASES))
def test_bad_config_gives_a_clear_error(case, builders):
    call, exc, pattern = SCRIPT_CASES[case]
    with pytest.raises(exc, match=pattern):
        call(builders)


def test_every_case_is_documented_and_every_documented_case_is_tested():
    doc = (REPO / "docs" / "bad-input.md").read_text()
    documented = set(re.findall(r"^\| `([a-z0-9-]+)` \|", doc, flags=re.M))
    assert documented == set(CASES) | set(SCRIPT_CASES)
