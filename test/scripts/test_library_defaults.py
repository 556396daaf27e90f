"""The library's constructor defaults are the training script's default configuration (MURAL, zigzag maze).

A user who builds the parts by hand gets the classifier, trainer, reward and pipeline the default run uses, except
where a value must depend on the task (the grid cache's bounds).
"""

from __future__ import annotations

import inspect
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.nml import MetaNML
from torchrl_mural.training import ClassifierTrainer, RewardPipeline
from torchrl_mural.transforms import GridRewardCache, MetaNMLRewardTransform

CONF = Path(__file__).resolve().parents[2] / "conf"


def _default_run(builders):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=[])
    cfg = builders.resolve_config(cfg)
    env = PointMazeEnv(cfg.env.layout)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10_000))
    rb.extend(TensorDict({"observation": torch.randn(100, 2)}, [100]))
    task = builders.make_task(cfg)
    return cfg, builders.make_reward_pipeline(cfg, env, task, rb, task.goal_examples(16)), rb


def test_meta_nml_defaults_are_the_default_run(builders):
    cfg, pipeline, rb = _default_run(builders)
    script, library = pipeline.model, MetaNML(2)
    names = [n for n in inspect.signature(MetaNML.__init__).parameters if n not in ("self", "in_features")]
    compared = 0
    for name in names:
        if name in ("input_encoder",):
            continue
        ours, theirs = getattr(script, name), getattr(library, name)
        assert ours == theirs, f"MetaNML({name}={theirs!r}) but the default run uses {ours!r}"
        compared += 1
    assert compared >= 19  # query_draw among them
    # the same fixed Fourier features in front of the MLP (classifier.encoding=fourier)
    assert type(script.input_encoder) is type(library.input_encoder)
    for (key, a), (_, b) in zip(script.input_encoder.state_dict().items(), library.input_encoder.state_dict().items()):
        assert torch.equal(a, b), key
    assert [p.shape for p in script.parameters()] == [p.shape for p in library.parameters()]


def test_trainer_reward_and_pipeline_defaults_are_the_default_run(builders):
    cfg, pipeline, rb = _default_run(builders)
    script_trainer = pipeline.learners["classifier"]
    trainer = ClassifierTrainer(MetaNML(2), torch.zeros(4, 2), rb)
    for name in (
        "every_epochs",
        "fit_steps",
        "initial_fit_steps",
        "negatives_per_fit",
        "negatives_cell_size",
        "negatives_cap_quantile",
        "in_keys",
    ):
        assert getattr(trainer, name) == getattr(script_trainer, name), name
    # the reward: grid-cached on the mazes (bounds are the task's: GridRewardCache needs them, bins 64 by default)
    grid = pipeline.transforms[0]
    assert isinstance(grid, GridRewardCache) and grid.bins == 64 == cfg.baseline.reward_cache
    script_reward, reward = grid.transform, MetaNMLRewardTransform(MetaNML(2))
    for name in ("reward_type", "score", "scale", "shift", "in_keys", "out_keys"):
        assert getattr(reward, name) == getattr(script_reward, name), name
    assert inspect.signature(RewardPipeline).parameters["placement"].default == pipeline.placement == "refresh"
