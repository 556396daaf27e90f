"""Config-driven builders of a MURAL run's parts (Hydra configs under ``conf/``): the task and envs, the reward
model (one table, :data:`REWARD_MODELS`), the reward transforms and learners, the SAC agent, loss, optimizer and
replay buffer. The training script, the reproduce scripts and the benchmarks build with these; a pipeline of one's
own can use them or the parts directly (docs/extending.md).

Examples:
    >>> from pathlib import Path
    >>> from hydra import compose, initialize_config_dir
    >>> import torchrl_mural
    >>> from torchrl_mural import builders
    >>> conf_dir = str(Path(torchrl_mural.__file__).parents[1] / "conf")  # the repository's configs
    >>> with initialize_config_dir(config_dir=conf_dir, version_base="1.3"):
    ...     cfg = builders.resolve_config(compose("config", overrides=["preset=smoke"]))
    >>> env = builders.make_env(cfg, batch_size=2, seed=0)
    >>> type(builders.make_classifier(cfg, env)).__name__, cfg.classifier.hidden_sizes
    ('MetaNML', [32, 32])
"""

from torchrl_mural.builders.agent import (
    make_encoder,
    make_loss,
    make_optimizer,
    make_replay_buffer,
    make_sac_agent,
    policy_delay,
)
from torchrl_mural.builders.config import (
    AUTO_CACHE_BINS,
    meta_nml_adaptation_mode,
    resolve_config,
    reward_cache_bins,
    sac_loss_kind,
)
from torchrl_mural.builders.envs import make_env, make_task
from torchrl_mural.builders.reward_models import (
    REWARD_MODELS,
    SCHEDULE_KEYS,
    BuildContext,
    RewardModelEntry,
    check_reward_model,
    classifier_in_features,
    make_classifier,
    make_classifier_encoder,
    make_reward_model,
    register_reward_model,
    state_box,
    success_classifiers,
)
from torchrl_mural.builders.rewards import make_reward_learners, make_reward_pipeline, make_reward_transforms

__all__ = [
    "AUTO_CACHE_BINS",
    "BuildContext",
    "REWARD_MODELS",
    "RewardModelEntry",
    "SCHEDULE_KEYS",
    "check_reward_model",
    "classifier_in_features",
    "make_classifier",
    "make_classifier_encoder",
    "make_encoder",
    "make_env",
    "make_loss",
    "make_optimizer",
    "make_replay_buffer",
    "make_reward_learners",
    "make_reward_model",
    "make_reward_pipeline",
    "make_reward_transforms",
    "make_sac_agent",
    "make_task",
    "meta_nml_adaptation_mode",
    "policy_delay",
    "register_reward_model",
    "resolve_config",
    "reward_cache_bins",
    "sac_loss_kind",
    "state_box",
    "success_classifiers",
]
