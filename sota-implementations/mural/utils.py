"""The training script's own helpers (TorchRL sota style): process setup, the logger and what it logs. The run's
parts are built by :mod:`torchrl_mural.builders`, which the reproduce scripts and benchmarks share."""

from __future__ import annotations

import importlib
import os
import random
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import get_logger


# -------------------------------------------------------------------------------------------------------- process
def resident_memory_mb() -> float:
    """Resident set size of this process in MiB (Linux /proc; the peak RSS elsewhere), logged every epoch."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def import_plugins(cfg: DictConfig) -> None:
    """Import the modules named in ``cfg.plugins`` (they register reward models, tasks or maze layouts)."""
    plugins = cfg.get("plugins") or []
    if isinstance(plugins, str) or not all(isinstance(name, str) for name in plugins):
        raise ValueError(f"plugins must be a list of module names, e.g. plugins=[my_pkg.parts], got {plugins!r}.")
    for name in plugins:
        importlib.import_module(name)


def seed_everything(cfg: DictConfig) -> None:
    torch.set_flush_denormal(True)  # kernel products of clustered RL data underflow to denormals: 2.5-3x slower
    # Small ops on an oversubscribed CPU (two runs on two cores) are >10x slower with 2 threads each.
    keep_num_threads(cfg)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    random.seed(cfg.seed)


def keep_num_threads(cfg: DictConfig) -> None:
    """Put torch's intra-op thread count back to ``cfg.num_threads`` where something changed it.

    TorchRL's batched envs (``SerialEnv``, which every simulator task steps in) raise the count to the process's
    initial pool in ``close()``, and the collector closes the train env on reaching ``total_frames``, before it
    yields its last batch: the last epoch's SAC updates then ran on 2 threads next to another run, 20-60x slower
    (10 minutes for one epoch of 1000 updates on the 2-core host)."""
    if cfg.num_threads and torch.get_num_threads() != cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)


def check_frames(cfg: DictConfig, min_states: int) -> None:
    frames_per_batch = cfg.collector.frames_per_batch
    if frames_per_batch % cfg.collector.num_envs:
        raise ValueError(
            f"collector.frames_per_batch ({frames_per_batch}) must be a multiple of collector.num_envs "
            f"({cfg.collector.num_envs})."
        )
    if frames_per_batch < min_states:
        raise ValueError(
            f"collector.frames_per_batch ({frames_per_batch}) is below the {min_states} stored states the first "
            f"classifier fit needs (classifier.adaptation_batch_size); raise it or lower adaptation_batch_size."
        )


def batch_metrics(batch, pipeline, task) -> dict[str, float]:
    """What the collected batch says: its learned reward (when labelled at collection), success, env return, and
    where its states lie (the task's visit metrics, e.g. the double-sided maze's side shares)."""
    metrics = {}
    if pipeline.placement in ("collector", "refresh"):  # otherwise the batch still holds the env's own reward
        metrics["train/learned_reward"] = float(batch["next", "reward"].mean())
    metrics["train/success_rate"] = float(batch["next", "success"].float().mean())
    metrics["train/env_return"] = float(batch["next", "env_reward"].sum(-2).mean())  # per env and epoch
    metrics["train/final_distance"] = float(batch["next", task.goal_distance_key][:, -1].mean())
    metrics.update({f"train/{key}": value for key, value in task.visit_metrics(batch["next"]).items()})
    return metrics


# -------------------------------------------------------------------------------------------------------- logging
def make_logger(cfg: DictConfig, run_dir: Path):
    backend = cfg.logger.backend
    if not backend:
        return None
    kwargs = {}
    if backend == "wandb":
        kwargs["wandb_kwargs"] = {
            "mode": cfg.logger.mode,
            "project": cfg.logger.project,
            "dir": str(run_dir),
            "config": OmegaConf.to_container(cfg, resolve=True),
        }
    return get_logger(
        backend, logger_name=str(run_dir / "logs"), experiment_name=f"{cfg.baseline.name}_{cfg.env.name}", **kwargs
    )


def flat_hparams(cfg: DictConfig) -> dict:
    """The config as ``{"a.b": scalar}``: tensorboard's hparams take only scalars and strings."""
    out = {}

    def walk(prefix: str, node) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(f"{prefix}.{key}" if prefix else str(key), value)
        else:
            out[prefix] = node if isinstance(node, (int, float, str, bool)) else str(node)

    walk("", OmegaConf.to_container(cfg, resolve=True))
    return out


def log_metrics(logger, metrics: dict, step: int) -> None:
    if logger is None:
        return
    for key, value in metrics.items():
        logger.log_scalar(key, value, step=step)


def log_image(logger, path: Path, step: int) -> None:
    """Pictures go to the run folder always, and to wandb as images when that backend is used."""
    if logger is not None and type(logger).__name__ == "WandbLogger":
        import wandb

        logger.experiment.log({"pictures": wandb.Image(str(path))}, step=step)
