"""The ``auto`` values of a run's config, turned into values in one place (:func:`resolve_config`)."""

from __future__ import annotations

from omegaconf import DictConfig

AUTO_CACHE_BINS = 64  # the grid of baseline.reward_cache=auto: 65 x 65 nodes over a 2-D maze
# What a task's env file may choose for the learner (its ``learner`` block, chosen by the task's oracle gate:
# docs/tasks.md), taken where the config says ``auto``; the value of every other task.
TASK_LEARNER_DEFAULTS = {
    "fourier_sigma": 1.0,  # network.fourier.sigma: set for maze coordinates of magnitude ~4
    "oracle_reward_scale": 0.25,  # baseline=oracle's reward_scale: -0.25 x maze distances up to ~20
    "init_random_frames": 1000,  # collector.init_random_frames: the authors' uniform-random warm-up
}


def resolve_config(cfg: DictConfig) -> DictConfig:
    """``cfg`` with its ``auto`` settings made values, so that the run logs what it ran with:
    ``baseline.reward_cache`` (:func:`reward_cache_bins`), ``classifier.adaptation_mode``
    (:func:`meta_nml_adaptation_mode`), ``optim.loss`` (:func:`sac_loss_kind`), and ``network.fourier.sigma``,
    the oracle's ``baseline.reward_scale`` and ``collector.init_random_frames``
    (:func:`task_learner_value`: the task's ``env.learner`` block, else :data:`TASK_LEARNER_DEFAULTS`). Everything
    else is Hydra's composition as it is (the per-preset and per-env classifier values are Hydra's specialised
    configs, ``conf/preset_classifier`` and ``conf/preset_env_classifier``).

    Examples:
        >>> from pathlib import Path
        >>> from hydra import compose, initialize_config_dir
        >>> import torchrl_mural
        >>> from torchrl_mural.builders import resolve_config
        >>> conf_dir = str(Path(torchrl_mural.__file__).parents[1] / "conf")
        >>> with initialize_config_dir(config_dir=conf_dir, version_base="1.3"):
        ...     cfg = resolve_config(compose("config", overrides=["env=spiral_maze"]))
        >>> cfg.classifier.adaptation_mode, cfg.baseline.reward_cache, cfg.network.fourier.sigma, cfg.optim.loss
        ('kernel', 64, 1.0, 'lean_sac')
        >>> cfg.collector.init_random_frames
        1000
    """
    if cfg.baseline.get("reward_cache") == "auto":
        cfg.baseline.reward_cache = reward_cache_bins(cfg)
    if cfg.classifier.get("adaptation_mode") == "auto":
        cfg.classifier.adaptation_mode = meta_nml_adaptation_mode(cfg)
    if cfg.optim.get("loss") == "auto":
        cfg.optim.loss = sac_loss_kind(cfg)
    if cfg.network.get("fourier") is not None and cfg.network.fourier.get("sigma") == "auto":
        cfg.network.fourier.sigma = task_learner_value(cfg, "fourier_sigma")
    if cfg.baseline.get("reward") == "oracle" and cfg.baseline.get("reward_scale") == "auto":
        cfg.baseline.reward_scale = task_learner_value(cfg, "oracle_reward_scale")
    if cfg.collector.get("init_random_frames") == "auto":
        cfg.collector.init_random_frames = task_learner_value(cfg, "init_random_frames")
    frames = cfg.collector.get("init_random_frames", 0)
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 0:
        raise ValueError(
            "collector.init_random_frames must be 'auto' or a whole number of env steps >= 0 "
            f"(env.learner.init_random_frames where the config says auto), got {frames!r}."
        )
    return cfg


def task_learner_value(cfg: DictConfig, name: str) -> float:
    """``env.learner.<name>`` where the task's env file chooses it, else :data:`TASK_LEARNER_DEFAULTS`'s value.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> task_learner_value(OmegaConf.create({"env": {"learner": {"fourier_sigma": 8.0}}}), "fourier_sigma")
        8.0
        >>> task_learner_value(OmegaConf.create({"env": {}}), "oracle_reward_scale")
        0.25
    """
    block = cfg.env.get("learner") or {}
    unknown = sorted(set(block) - set(TASK_LEARNER_DEFAULTS))
    if unknown:
        raise ValueError(f"env.learner has unknown keys {unknown}; expected some of {sorted(TASK_LEARNER_DEFAULTS)}.")
    value = block.get(name)
    return TASK_LEARNER_DEFAULTS[name] if value is None else value


def reward_cache_bins(cfg: DictConfig) -> int | None:
    """``baseline.reward_cache`` as a bin count, or ``None`` for no grid cache.

    ``"auto"``: :data:`AUTO_CACHE_BINS` for a learned reward on the 2-D point mazes (``env.kind: point_maze``), none
    elsewhere (a grid over a MuJoCo task's state has too many nodes to be cheaper than labelling the buffer).
    """
    bins = cfg.baseline.get("reward_cache")
    if bins == "auto":
        learned = cfg.baseline.get("reward") in ("classifier", "distance")
        return AUTO_CACHE_BINS if learned and cfg.env.get("kind") == "point_maze" else None
    if bins is None:
        return None
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
        raise ValueError(f"baseline.reward_cache must be 'auto', null or a number of bins >= 1, got {bins!r}.")
    return bins


def meta_nml_adaptation_mode(cfg: DictConfig) -> str:
    """``classifier.adaptation_mode``, with ``"auto"`` read as ``"kernel"`` when the reward is grid-cached and
    ``"shared"`` otherwise: kernel-drawn labels cost ~6x the shared draw's, affordable for a grid's few thousand
    nodes after each fit but not for relabelling a whole buffer (docs/deviations.md)."""
    mode = cfg.classifier.get("adaptation_mode", "shared")
    if mode != "auto":
        return mode
    return "kernel" if reward_cache_bins(cfg) else "shared"


def sac_loss_kind(cfg: DictConfig) -> str:
    """``optim.loss``, with ``"auto"`` read as ``"lean_sac"`` wherever LeanSACLoss can stack the critic (an MLP of
    Linear and ReLU layers behind a fixed encoder) and ``"sac"`` otherwise (``network.critic_layer_norm``, a
    learnable Fourier encoding). Built from one seed, the two give the same numbers to the bit
    (test/objectives/test_lean_sac.py); the lean step costs ~0.75x SACLoss's (benchmarks/results/bench_epoch_sac.md).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> sac_loss_kind(OmegaConf.create({"optim": {"loss": "auto"}, "network": {"critic_layer_norm": True}}))
        'sac'
    """
    kind = cfg.optim.get("loss", "sac")
    if kind != "auto":
        return kind
    network = cfg.network
    learnable = network.get("encoding") == "fourier" and (network.get("fourier") or {}).get("learnable", False)
    return "sac" if network.get("critic_layer_norm", False) or learnable else "lean_sac"
