"""MURAL: SAC from success examples with a meta-NML (or other) success-classifier reward.

    python sota-implementations/mural/mural.py                       # MURAL, zigzag maze, cpu preset
    python sota-implementations/mural/mural.py env=spiral_maze preset=smoke logger=csv
    python sota-implementations/mural/mural.py -m classifier.lambda_dist=0.5,1 classifier.hidden_sizes='[512,512]','[2048,2048]'
    python sota-implementations/mural/mural.py hydra.run.dir=<run folder> resume=true   # continue a run

Each epoch: collect ``collector.frames_per_batch`` env steps with the current policy (the learned reward is
written by the baseline's transforms: on sampled batches by default, see ``baseline.reward_placement``), run ``utd_ratio x frames`` SAC updates, refit
the classifier on success examples vs replay states (warm start), evaluate every ``eval.every_epochs`` epochs
(ground-truth success, pictures), and checkpoint. Metrics go to the logger and to ``<run>/metrics.jsonl``.
"""
from __future__ import annotations

import os
import random
import shutil
import sys
import time
from collections import defaultdict
from pathlib import Path

import hydra
import numpy as np
import torch
import tqdm
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector

from torchrl_mural.plotting import training_snapshot
from torchrl.envs import Compose
from torchrl_mural.transforms import KeepEnvRewardTransform
from torchrl_mural.training import (
    MetricsFile,
    evaluate_policy,
    has_checkpoint,
    latest_checkpoint,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from utils import (
    apply_env_paper,
    flat_hparams,
    log_image,
    log_metrics,
    make_classifier,
    make_env,
    make_logger,
    make_loss,
    make_optimizer,
    make_replay_buffer,
    make_reward_learners,
    make_reward_transforms,
    make_sac_agent,
    make_task,
    relabel_storage,
    reward_map,
    buffer_digest,
    state_digest,
)

try:  # Launchers that pickle the job (submitit, Ray) ship this folder's helpers by value: job processes cannot
    import cloudpickle  # import `utils`, which is not on their sys.path.

    cloudpickle.register_pickle_by_value(sys.modules["utils"])
except (ImportError, AttributeError):
    pass


def resident_memory_mb() -> float:
    """Resident set size of this process in MiB (Linux /proc; the peak RSS elsewhere), logged every epoch."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class Timed:
    """Wrap a callable and add its wall time to ``timings[name]`` (the reward labelling inside the collector)."""

    def __init__(self, fn, timings: dict, name: str) -> None:
        self.fn, self.timings, self.name = fn, timings, name

    def __call__(self, *args, **kwargs):
        start = time.perf_counter()
        out = self.fn(*args, **kwargs)
        self.timings[self.name] += time.perf_counter() - start
        return out


@hydra.main(version_base="1.3", config_path="../../conf", config_name="config")
def main(cfg: DictConfig) -> dict:
    cfg = apply_env_paper(cfg)
    torch.set_flush_denormal(True)  # kernel products of clustered RL data underflow to denormals: 2.5-3x slower
    if cfg.num_threads:
        # Small ops on an oversubscribed CPU (two runs on two cores) are >10x slower with 2 threads each.
        torch.set_num_threads(cfg.num_threads)
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    ckpt_dir = run_dir / "checkpoint"
    pictures_dir = run_dir / "pictures"
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    random.seed(cfg.seed)

    frames_per_batch = cfg.collector.frames_per_batch
    if frames_per_batch % cfg.collector.num_envs:
        raise ValueError(
            f"collector.frames_per_batch ({frames_per_batch}) must be a multiple of collector.num_envs "
            f"({cfg.collector.num_envs})."
        )
    train_env = make_env(cfg, batch_size=cfg.collector.num_envs, seed=cfg.seed)
    eval_env = make_env(cfg, batch_size=cfg.eval.num_episodes, seed=cfg.seed + 10_000)
    task = make_task(cfg)  # None for the point mazes
    examples_rng = torch.Generator().manual_seed(cfg.seed)
    if task is None:
        goal_positions = train_env.goal_example_positions(cfg.env.num_goal_examples, generator=examples_rng)
        success_examples = train_env.observe(goal_positions)
    else:  # success examples made offline from goal configurations of the simulator
        goal_positions = None
        success_examples = task.goal_examples(cfg.env.num_goal_examples, generator=examples_rng).to(cfg.device)
    distance_key = cfg.env.get("distance_key", "maze_distance")
    maze = task is None

    # The learned reward: a classifier (MURAL, VICE...), a goal distance (DDL) or none (sparse SAC), plus bonuses.
    classifier = make_classifier(cfg, train_env)
    if classifier is not None:
        classifier = classifier.to(cfg.device)
    goal_state = train_env.observe(torch.tensor(train_env.layout.goal)) if maze else task.goal_state().to(cfg.device)
    reward_transforms = [t.to(cfg.device) for t in make_reward_transforms(cfg, classifier, train_env, goal_state=goal_state)]
    placement = cfg.baseline.reward_placement
    if placement not in ("collector", "replay_buffer", "refresh"):
        raise ValueError(
            f"baseline.reward_placement must be 'collector', 'replay_buffer' or 'refresh', got {placement!r}."
        )
    actor, qvalue = make_sac_agent(cfg, train_env)
    loss_module, target_updater = make_loss(cfg, actor, qvalue)
    optimizer = make_optimizer(cfg, loss_module)
    replay_buffer = make_replay_buffer(cfg, reward_transforms if placement == "replay_buffer" else ())
    learners = make_reward_learners(cfg, classifier, reward_transforms, replay_buffer, success_examples)
    batch_learners = [lr for lr in learners.values() if hasattr(lr, "on_batch")]
    has_counts = any(hasattr(t, "counts") for t in reward_transforms)  # a count table grows every collection
    needed = getattr(learners.get("classifier"), "min_states", 1)
    if frames_per_batch < needed:
        raise ValueError(
            f"collector.frames_per_batch ({frames_per_batch}) is below the {needed} stored states the first "
            f"classifier fit needs (classifier.adaptation_batch_size); raise it or lower adaptation_batch_size."
        )

    epoch, frames_done = 0, 0
    metrics_file = MetricsFile(run_dir / "metrics.jsonl")
    if cfg.resume:
        if not has_checkpoint(ckpt_dir):
            raise FileNotFoundError(
                f"resume=true but {ckpt_dir} holds no checkpoint; pass the run's folder as hydra.run.dir=<folder>."
            )
        state = load_checkpoint(ckpt_dir, replay_buffer)
        saved = state["config"]
        for key in ("baseline", "classifier", "env"):
            if saved[key]["name"] != cfg[key].name:
                raise ValueError(
                    f"resume=true with {key}={cfg[key].name}, but the checkpoint in {ckpt_dir} was written with "
                    f"{key}={saved[key]['name']}; resume with the run's own config."
                )
        if len(state["reward_transforms"]) != len(reward_transforms):
            raise ValueError("the checkpoint's reward transforms do not match this config's; resume with the run's config.")
        loss_module.load_state_dict(state["loss"])
        optimizer.load_state_dict(state["optimizer"])
        if classifier is not None:  # weights, optimizer state and e.g. meta-NML's context (its extra state)
            classifier.load_state_dict(state["classifier"])
        for name, learner in learners.items():
            learner.load_state_dict(state["learners"][name])
        for t, t_state in zip(reward_transforms, state["reward_transforms"]):
            t.load_state_dict(t_state)
        success_examples, goal_positions = state["success_examples"], state["goal_positions"]
        epoch, frames_done = state["epoch"], state["frames"]
        set_rng_state(state["rng"])
        # Epochs after the checkpoint were lost with the crash: drop their metrics so that none is duplicated.
        metrics_file.truncate_after(epoch)
        print(
            f"resumed from {latest_checkpoint(ckpt_dir).name}: epoch={epoch} frames={frames_done} "
            f"buffer={len(replay_buffer)} buffer_digest={buffer_digest(replay_buffer)} "
            f"classifier_digest={state_digest(classifier)}"
        )
    else:  # a fresh run in this folder: nothing of an earlier run may be resumed or pruned by mistake
        if metrics_file.path.exists():
            metrics_file.path.unlink()
        shutil.rmtree(ckpt_dir, ignore_errors=True)

    total_frames = cfg.collector.total_frames
    remaining = total_frames - frames_done
    if remaining <= 0:
        print(f"Run already complete ({frames_done} frames) in {run_dir}")
        return {"frames": frames_done}
    timings: dict[str, float] = defaultdict(float)
    # The env's own reward is kept as ("next", "env_reward") before any learned reward overwrites it.
    postproc = KeepEnvRewardTransform()
    if placement in ("collector", "refresh") and reward_transforms:
        keep, label = postproc, Timed(Compose(*reward_transforms), timings, "label")
        postproc = lambda td: label(keep(td))  # noqa: E731
    collector = Collector(
        train_env,
        actor,
        frames_per_batch=frames_per_batch,
        total_frames=remaining,
        init_random_frames=max(0, cfg.collector.init_random_frames - frames_done),
        postproc=postproc,
        auto_register_policy_transforms=False,
    )
    logger = make_logger(cfg, run_dir)
    print(f"run folder: {run_dir} (metrics.jsonl, pictures/, checkpoint/, logs/)")
    if logger is not None and frames_done == 0:
        logger.log_hparams(flat_hparams(cfg))
    num_updates = int(frames_per_batch * cfg.optim.utd_ratio)
    pbar = tqdm.tqdm(total=total_frames, initial=frames_done, desc=f"{cfg.baseline.name} {cfg.env.name}", unit="frames")
    last_eval: dict[str, float] = {}
    start_wall = time.perf_counter()
    tick = time.perf_counter()
    result: dict = {}
    for batch in collector:
        timings["collect"] += time.perf_counter() - tick - timings["label"]
        metrics: dict[str, float] = {}
        replay_buffer.extend(batch.reshape(-1))
        frames_done += batch.numel()
        epoch += 1
        if placement in ("collector", "refresh"):  # otherwise the batch still holds the env's own reward
            metrics["train/learned_reward"] = float(batch["next", "reward"].mean())
        metrics["train/success_rate"] = float(batch["next", "success"].float().mean())
        metrics["train/env_return"] = float(batch["next", "env_reward"].sum(-2).mean())  # per env and epoch
        metrics["train/final_distance"] = float(batch["next", distance_key][:, -1].mean())

        # SAC updates (after the initial random frames, as the collector's warm-up).
        t0 = time.perf_counter()
        if frames_done >= cfg.collector.init_random_frames and num_updates:
            loss_sums: dict[str, float] = defaultdict(float)
            for update in range(num_updates):
                sample = replay_buffer.sample()
                loss_td = loss_module(sample)
                loss = loss_td["loss_actor"] + loss_td["loss_qvalue"] + loss_td["loss_alpha"]
                if not torch.isfinite(loss):  # stop before the optimizer spreads it into every weight
                    parts = {k: float(loss_td[k].detach()) for k in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")}
                    raise FloatingPointError(f"the SAC loss is not finite at epoch {epoch}, update {update}: {parts}")
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                target_updater.step()
                for key in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
                    loss_sums[key] += float(loss_td[key].detach())
                for learner in batch_learners:  # e.g. the RND predictor, trained on the SAC batch
                    for key, value in learner.on_batch(sample).items():
                        loss_sums[key] += value
            metrics.update({(k if "/" in k else f"sac/{k}"): v / num_updates for k, v in loss_sums.items()})
            if placement == "replay_buffer":
                metrics["train/learned_reward"] = float(sample["next", "reward"].mean())
        timings["sac_update"] += time.perf_counter() - t0
        collector.update_policy_weights_()

        # Reward models (meta-NML every k epochs warm-started, VICE's n_VICE steps, DDL's distance).
        t0 = time.perf_counter()
        models_changed = bool(batch_learners)  # per-batch learners (RND) change every update
        for learner in learners.values():
            diagnostics = learner.step(epoch - 1)
            if diagnostics:
                metrics.update(diagnostics)
                models_changed = True
        timings["classifier_train"] += time.perf_counter() - t0

        # "refresh": the reward models just changed, so every stored transition is relabelled once with them.
        if placement == "refresh" and reward_transforms and (models_changed or has_counts):
            t0 = time.perf_counter()
            relabel_storage(replay_buffer, reward_transforms)
            timings["label"] += time.perf_counter() - t0

        # Evaluation and pictures.
        if epoch % cfg.eval.every_epochs == 0 or frames_done >= total_frames:
            t0 = time.perf_counter()
            last_eval, rollout = evaluate_policy(
                actor, eval_env, max_steps=cfg.env.max_episode_steps, distance_key=distance_key
            )
            metrics.update(last_eval)
            timings["eval"] += time.perf_counter() - t0
            if cfg.eval.pictures and maze:  # state-space pictures exist for the 2-D mazes
                t0 = time.perf_counter()
                stored = replay_buffer.storage[: len(replay_buffer)]
                trajectories = torch.cat([rollout["position"][..., :1, :], rollout["next", "position"]], dim=-2)
                path = training_snapshot(
                    train_env.layout,
                    pictures_dir / f"epoch_{epoch:04d}.png",
                    reward_fn=reward_map(reward_transforms, train_env),
                    visited_positions=stored["position"],
                    eval_positions=trajectories,
                    goal_positions=goal_positions,
                    resolution=cfg.eval.picture_resolution,
                    title=f"(epoch {epoch}, {frames_done} frames)",
                )
                log_image(logger, path, frames_done)
                timings["pictures"] += time.perf_counter() - t0

        # Checkpoint (atomic), then metrics.
        if epoch % cfg.checkpoint.every_epochs == 0 or frames_done >= total_frames:
            t0 = time.perf_counter()
            save_checkpoint(
                ckpt_dir,
                {
                    "loss": loss_module.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "classifier": classifier.state_dict() if classifier is not None else None,
                    "learners": {name: learner.state_dict() for name, learner in learners.items()},
                    "reward_transforms": [t.state_dict() for t in reward_transforms],
                    "success_examples": success_examples,
                    "goal_positions": goal_positions,
                    "epoch": epoch,
                    "frames": frames_done,
                    "rng": rng_state(),
                    "config": OmegaConf.to_container(cfg, resolve=True),
                },
                replay_buffer,
                step=epoch,
                preserve=cfg.checkpoint.get("snapshot_epochs") or (),
            )
            timings["checkpoint"] += time.perf_counter() - t0
        metrics.update({f"time/{k}": v for k, v in timings.items()})
        elapsed = time.perf_counter() - start_wall
        metrics["time/fps"] = (frames_done - (total_frames - remaining)) / max(elapsed, 1e-9)
        metrics["sys/rss_mb"] = resident_memory_mb()
        metrics["epoch"], metrics["frames"] = epoch, frames_done
        log_metrics(logger, metrics, frames_done)
        metrics_file.write(metrics)
        pbar.update(batch.numel())
        pbar.set_postfix(success=last_eval.get("eval/success_rate", float("nan")), fps=round(metrics["time/fps"]))
        result = metrics
        timings.clear()
        tick = time.perf_counter()

    pbar.close()
    collector.shutdown()
    print(f"metrics: {metrics_file.path}\npictures: {pictures_dir}\ncheckpoint: {ckpt_dir}")
    return result


if __name__ == "__main__":
    main()
