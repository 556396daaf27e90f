"""The ``auto`` values of a run's config, turned into values in one place (:func:`resolve_config`)."""

from __future__ import annotations

from omegaconf import DictConfig

AUTO_CACHE_BINS = 64  # the grid of baseline.reward_cache=auto: 65 x 65 nodes over a 2-D maze


def resolve_config(cfg: DictConfig) -> DictConfig:
    """``cfg`` with its ``auto`` settings made values, so that the run logs what it ran with:
    ``baseline.reward_cache`` (:func:`reward_cache_bins`) and ``classifier.adaptation_mode``
    (:func:`meta_nml_adaptation_mode`). Everything else is Hydra's composition as it is (the per-preset and per-env
    classifier values are Hydra's specialised configs, ``conf/preset_classifier`` and ``conf/preset_env_classifier``).

    Examples:
        >>> from pathlib import Path
        >>> from hydra import compose, initialize_config_dir
        >>> import torchrl_mural
        >>> from torchrl_mural.builders import resolve_config
        >>> conf_dir = str(Path(torchrl_mural.__file__).parents[1] / "conf")
        >>> with initialize_config_dir(config_dir=conf_dir, version_base="1.3"):
        ...     cfg = resolve_config(compose("config", overrides=["env=spiral_maze"]))
        >>> cfg.classifier.adaptation_mode, cfg.baseline.reward_cache
        ('kernel', 64)
    """
    if cfg.baseline.get("reward_cache") == "auto":
        cfg.baseline.reward_cache = reward_cache_bins(cfg)
    if cfg.classifier.get("adaptation_mode") == "auto":
        cfg.classifier.adaptation_mode = meta_nml_adaptation_mode(cfg)
    return cfg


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
