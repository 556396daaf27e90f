"""The learned reward of a run, from ``cfg.baseline`` and ``cfg.classifier``: its transforms, the learners that train
its models, and the :class:`~torchrl_mural.training.RewardPipeline` that holds them."""

from __future__ import annotations

import torch
from omegaconf import DictConfig
from torchrl.envs import EnvBase

from torchrl_mural.builders.config import reward_cache_bins, task_learner_value
from torchrl_mural.builders.reward_models import (
    REQUIRED_SCHEDULE_KEYS,
    check_reward_model,
    classifier_in_features,
    make_reward_model,
    state_box,
)
from torchrl_mural.nml import MetaNML
from torchrl_mural.nml.mle import make_mlp
from torchrl_mural.objectives import DynamicalDistance, DynamicalDistanceLoss
from torchrl_mural.training import PLACEMENTS, ClassifierTrainer, DistanceTrainer, RewardPipeline, RNDTrainer
from torchrl_mural.transforms import (
    AddEnvRewardTransform,
    ClassifierRewardTransform,
    CountBonusTransform,
    GoalDistanceRewardTransform,
    GridRewardCache,
    MetaNMLRewardTransform,
    OracleDistanceRewardTransform,
    RNDBonusTransform,
)


def make_reward_transforms(cfg: DictConfig, model, env: EnvBase, goal_state: torch.Tensor | None = None) -> list:
    """The reward transforms of ``cfg.baseline``, in order: the learned reward (which overwrites
    ``("next", "reward")``), then the exploration bonuses that add to it. Empty for ``baseline.reward=env``."""
    base = cfg.baseline
    check_reward_model(cfg, model)
    keys = list(cfg.env.classifier_keys)
    transforms = []
    if base.reward == "classifier":
        kwargs = dict(
            in_keys=keys,
            out_keys=["reward"],
            reward_type=base.reward_type,
            score=base.score,
            scale=base.reward_scale,
            shift=base.get("reward_shift", 0.0),
        )
        cls = MetaNMLRewardTransform if isinstance(model, MetaNML) else ClassifierRewardTransform
        transforms.append(cls(model, **kwargs))
    elif base.reward == "distance":
        if goal_state is None:
            raise ValueError("baseline.reward=distance needs the goal state.")
        transforms.append(
            GoalDistanceRewardTransform(model, goal_state, in_keys=keys, score=base.score, scale=base.reward_scale)
        )
    elif base.reward == "oracle":  # privileged: the env's ground-truth goal distance (diagnosis only)
        distance_key = cfg.env.get("distance_key", "maze_distance")
        scale = task_learner_value(cfg, "oracle_reward_scale") if base.reward_scale == "auto" else base.reward_scale
        transforms.append(OracleDistanceRewardTransform(distance_key=distance_key, scale=scale))
    elif base.reward != "env":
        raise ValueError(f"baseline.reward must be 'classifier', 'distance', 'oracle' or 'env', got {base.reward!r}.")
    cache_bins = reward_cache_bins(cfg)
    if cache_bins:  # the learned reward read from a grid rebuilt after each model update (low-d states only)
        if base.reward not in ("classifier", "distance"):
            raise ValueError(f"baseline.reward_cache needs a learned reward, got baseline.reward={base.reward}.")
        low, high = state_box(cfg, env, need="baseline.reward_cache")
        transforms[0] = GridRewardCache(transforms[0], low, high, bins=cache_bins)
    if base.get("count_bonus"):
        cb = base.count_bonus
        low, high = state_box(cfg, env)
        transforms.append(
            CountBonusTransform(low, high, bins=int(cb.bins), power=cb.power, scale=cb.scale, in_keys=keys)
        )
    if base.get("rnd"):
        rnd = base.rnd
        d = classifier_in_features(cfg, env)
        target = make_mlp(d, tuple(rnd.hidden_sizes), int(rnd.out_features))
        with torch.no_grad():  # the authors redraw every target weight and bias from N(0, 0.1)
            for p in target.parameters():
                p.normal_(0.0, rnd.target_init_std)
        predictor = make_mlp(d, tuple(rnd.hidden_sizes), int(rnd.out_features))
        transforms.append(RNDBonusTransform(target, predictor, in_keys=keys, scale=rnd.scale, score=base.score))
    if transforms and cfg.env.get("add_env_reward", False):
        # The env's own reward (e.g. hidden sparse rewards, appendix A.5.2) is paid on top of the learned one, as
        # the authors' VICE adds r_env; their released maze kwargs never passed it on (mural-original-notes §7).
        transforms.append(AddEnvRewardTransform())
    return transforms


def make_reward_learners(
    cfg: DictConfig, model, transforms: list, replay_buffer, success_examples, heldout_examples=None
) -> dict:
    """What trains the reward models, by name (:class:`~torchrl_mural.training.RewardLearner`)."""
    learners = {}
    schedule = cfg.classifier
    if isinstance(model, DynamicalDistance):
        learners["distance"] = DistanceTrainer(
            DynamicalDistanceLoss(model),
            replay_buffer,
            frames_per_epoch=cfg.collector.frames_per_batch,
            train_every=schedule.train_every,
            steps_per_train=schedule.steps_per_train,
            batch_size=schedule.batch_size,
            max_gap=cfg.env.max_episode_steps,
            lr=schedule.lr,
            in_keys=list(cfg.env.classifier_keys),
        )
    elif model is not None:
        missing = [k for k in REQUIRED_SCHEDULE_KEYS if k not in schedule]
        if missing:
            raise ValueError(f"classifier config {schedule.name!r} lacks the schedule keys {missing}.")
        learners["classifier"] = ClassifierTrainer(
            model,
            success_examples,
            replay_buffer,
            in_keys=list(cfg.env.classifier_keys),
            every_epochs=schedule.every_epochs,
            fit_steps=schedule.fit_steps,
            initial_fit_steps=schedule.initial_fit_steps,
            negatives_per_fit=schedule.negatives_per_fit,
            negatives_cell_size=schedule.get("negatives_cell_size", None),
            negatives_cap_quantile=schedule.get("negatives_cap_quantile", 0.5),
            heldout_examples=heldout_examples,
        )
    for t in transforms:
        if isinstance(t, RNDBonusTransform):
            learners["rnd"] = RNDTrainer(t, lr=cfg.baseline.rnd.lr)
    return learners


def make_reward_pipeline(
    cfg: DictConfig, env: EnvBase, task, replay_buffer, success_examples, heldout_examples=None
) -> RewardPipeline:
    """The run's learned reward: model, transforms, learners and ``baseline.reward_placement`` in one object.
    ``heldout_examples``: goal examples never trained on, scored after each fit (``p_success_goal_heldout``)."""
    model = make_reward_model(cfg, env)
    if model is not None:
        model = model.to(cfg.device)
    goal_state = task.goal_state().to(cfg.device)
    transforms = [t.to(cfg.device) for t in make_reward_transforms(cfg, model, env, goal_state=goal_state)]
    learners = make_reward_learners(cfg, model, transforms, replay_buffer, success_examples, heldout_examples)
    placement = cfg.baseline.reward_placement
    if placement not in PLACEMENTS:
        raise ValueError(f"baseline.reward_placement must be one of {list(PLACEMENTS)}, got {placement!r}.")
    return RewardPipeline(transforms, learners, placement=placement, replay_buffer=replay_buffer, model=model)
