"""MURAL: SAC from success examples with a meta-NML (or other) success-classifier reward.

    python sota-implementations/mural/mural.py                       # MURAL, zigzag maze, cpu preset
    python sota-implementations/mural/mural.py env=spiral_maze preset=smoke logger=csv
    python sota-implementations/mural/mural.py -m classifier.lambda_dist=0.5,1 \\
        classifier.hidden_sizes='[512,512]','[2048,2048]'
    python sota-implementations/mural/mural.py hydra.run.dir=<run folder> resume=true   # continue a run

Each epoch: collect ``collector.frames_per_batch`` env steps with the current policy (the learned reward is written by
the baseline's transforms: on sampled batches by default, see ``baseline.reward_placement``), run ``utd_ratio x frames``
SAC updates, refit the classifier on success examples vs replay states (warm start), evaluate every
``eval.every_epochs`` epochs (ground-truth success, pictures), and checkpoint. Metrics go to the logger and to
``<run>/metrics.jsonl``.
"""

from __future__ import annotations

import shutil
import sys
import time
from collections import defaultdict
from pathlib import Path

import hydra
import torch
import tqdm
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector

from torchrl_mural.builders import (
    make_env,
    make_loss,
    make_optimizer,
    make_replay_buffer,
    make_reward_pipeline,
    make_sac_agent,
    make_task,
    policy_delay,
    resolve_config,
)
from torchrl_mural.plotting import task_snapshot
from torchrl_mural.training import (
    MetricsFile,
    SACUpdater,
    buffer_digest,
    evaluate_policy,
    has_checkpoint,
    latest_checkpoint,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
    state_digest,
)
from utils import (
    batch_metrics,
    check_frames,
    flat_hparams,
    import_plugins,
    keep_num_threads,
    log_image,
    log_metrics,
    make_logger,
    resident_memory_mb,
    seed_everything,
)

try:  # Launchers that pickle the job (submitit, Ray) ship this folder's helpers by value: job processes cannot
    import cloudpickle  # import `utils` from this folder.

    cloudpickle.register_pickle_by_value(sys.modules["utils"])
except (ImportError, AttributeError):
    pass


def run_state(updater, pipeline, task, success_examples, epoch: int, frames: int, cfg: DictConfig) -> dict:
    """Everything a resumed run needs besides the replay buffer (the checkpoint's keys)."""
    return {
        **updater.state_dict(),  # loss, optimizer
        **pipeline.state_dict(),  # classifier, learners, reward_transforms
        "success_examples": success_examples,
        "goal_positions": task.example_positions,
        "epoch": epoch,
        "frames": frames,
        "rng": rng_state(),
        "config": OmegaConf.to_container(cfg, resolve=True),
    }


# what a resumed run must share with its checkpoint (another value would load wrongly or change the run midway)
_RESUME_MUST_MATCH = (
    "baseline.name classifier.name env.name optim.loss optim.utd_ratio classifier.query_draw optim.crossq.policy_delay"
    " env.task_options.actuator_gear"
).split()
# what a checkpoint written before the key existed ran with (the ant: gymnasium's gear)
_BEFORE_THE_KEY = {"optim.loss": "sac", "classifier.query_draw": "resample", "env.task_options.actuator_gear": 150.0}


def resume_mismatch(cfg, saved) -> tuple[str, object, object] | None:
    """The first ``(key, ours, the checkpoint's)`` of ``_RESUME_MUST_MATCH`` where ``cfg`` and the checkpoint's config
    ``saved`` differ (None: they agree). A key the checkpoint lacks came after the run: it ran as ``_BEFORE_THE_KEY``
    says, where our config has the key at all (a classifier without a query draw has none to match)."""
    for key in _RESUME_MUST_MATCH:
        ours = OmegaConf.select(cfg, key)
        theirs = OmegaConf.select(saved, key, default=_BEFORE_THE_KEY.get(key) if ours is not None else None)
        if theirs is not None and ours != theirs:
            return key, ours, theirs
    return None


def resume_run(cfg, ckpt_dir, replay_buffer, updater, pipeline, task, metrics_file) -> tuple[torch.Tensor, int, int]:
    """Load the latest checkpoint of ``ckpt_dir``; the success examples, epoch and frames it holds."""
    if not has_checkpoint(ckpt_dir):
        raise FileNotFoundError(
            f"resume=true but {ckpt_dir} holds no checkpoint; pass the run's folder as hydra.run.dir=<folder>."
        )
    state = load_checkpoint(ckpt_dir, replay_buffer)
    mismatch = resume_mismatch(cfg, OmegaConf.create(state["config"]))
    if mismatch is not None:
        key, ours, theirs = mismatch
        raise ValueError(
            f"resume=true with {key}={ours}, but the checkpoint in {ckpt_dir} was written with "
            f"{key}={theirs}; resume with the run's own config (its .hydra/overrides.yaml, or {key}={theirs})."
        )
    updater.load_state_dict(state)
    pipeline.load_state_dict(state)
    task.example_positions = state["goal_positions"]
    set_rng_state(state["rng"])
    metrics_file.truncate_after(state["epoch"])  # epochs after the checkpoint were lost: no duplicated rows
    print(
        f"resumed from {latest_checkpoint(ckpt_dir).name}: epoch={state['epoch']} frames={state['frames']} "
        f"buffer={len(replay_buffer)} buffer_digest={buffer_digest(replay_buffer)} "
        f"classifier_digest={state_digest(pipeline.model)}"
    )
    return state["success_examples"], state["epoch"], state["frames"]


def evaluate(
    cfg, actor, eval_env, task, pipeline, replay_buffer, logger, timings, pictures_dir: Path, epoch: int, frames: int
) -> dict:
    """Deterministic eval episodes (ground-truth success and distance), then the task's training picture."""
    t0 = time.perf_counter()
    metrics, rollout = evaluate_policy(
        actor, eval_env, max_steps=cfg.env.max_episode_steps, distance_key=task.goal_distance_key
    )
    metrics.update({f"eval/{key}": value for key, value in task.visit_metrics(rollout["next"]).items()})
    timings["eval"] += time.perf_counter() - t0
    if cfg.eval.pictures:
        t0 = time.perf_counter()
        path = task_snapshot(
            task,
            pictures_dir / f"epoch_{epoch:04d}.png",
            reward=pipeline.reward,
            stored=replay_buffer.storage[: len(replay_buffer)],
            rollout=rollout,
            resolution=cfg.eval.picture_resolution,
            title=f"(epoch {epoch}, {frames} frames)",
        )
        if path is not None:  # tasks without state-space pictures return None
            log_image(logger, path, frames)
            timings["pictures"] += time.perf_counter() - t0
    return metrics


@hydra.main(version_base="1.3", config_path="../../conf", config_name="config")
def main(cfg: DictConfig) -> dict:
    import_plugins(cfg)
    cfg = resolve_config(cfg)
    seed_everything(cfg)
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    ckpt_dir, pictures_dir = run_dir / "checkpoint", run_dir / "pictures"

    # Build: task and envs, success examples, replay buffer, the learned reward, the SAC agent.
    task = make_task(cfg)
    train_env = make_env(cfg, batch_size=cfg.collector.num_envs, seed=cfg.seed, task=task)
    eval_env = make_env(cfg, batch_size=cfg.eval.num_episodes, seed=cfg.seed + 10_000, task=task)
    # States across the whole success region, never trained on (own generator): the held-out p(goal) diagnostic.
    heldout = task.success_states(128, generator=torch.Generator().manual_seed(cfg.seed + 777)).to(cfg.device)
    examples_rng = torch.Generator().manual_seed(cfg.seed)
    success_examples = task.goal_examples(cfg.env.num_goal_examples, generator=examples_rng).to(cfg.device)
    replay_buffer = make_replay_buffer(cfg)
    pipeline = make_reward_pipeline(cfg, train_env, task, replay_buffer, success_examples, heldout)
    check_frames(cfg, pipeline.min_states)
    actor, qvalue = make_sac_agent(cfg, train_env)
    loss_module, target_updater = make_loss(cfg, actor, qvalue)
    updater = SACUpdater(loss_module, make_optimizer(cfg, loss_module), target_updater, policy_delay=policy_delay(cfg))

    epoch, frames_done = 0, 0
    metrics_file = MetricsFile(run_dir / "metrics.jsonl")
    if cfg.resume:
        success_examples, epoch, frames_done = resume_run(
            cfg, ckpt_dir, replay_buffer, updater, pipeline, task, metrics_file
        )
    else:  # a fresh run in this folder: nothing of an earlier run may be resumed or pruned by mistake
        if metrics_file.path.exists():
            metrics_file.path.unlink()
        shutil.rmtree(ckpt_dir, ignore_errors=True)
    total_frames, start_frames = cfg.collector.total_frames, frames_done
    if total_frames <= frames_done:
        print(f"Run already complete ({frames_done} frames) in {run_dir}")
        return {"frames": frames_done}
    collector = Collector(
        train_env,
        actor,
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=total_frames - frames_done,
        init_random_frames=max(0, cfg.collector.init_random_frames - frames_done),
        postproc=pipeline.postproc,  # keeps the env reward, then labels (collector / refresh placements)
        auto_register_policy_transforms=False,
    )
    logger = make_logger(cfg, run_dir)
    print(f"run folder: {run_dir} (metrics.jsonl, pictures/, checkpoint/, logs/)")
    if logger is not None and frames_done == 0:
        logger.log_hparams(flat_hparams(cfg))
    num_updates = int(cfg.collector.frames_per_batch * cfg.optim.utd_ratio)
    pbar = tqdm.tqdm(total=total_frames, initial=frames_done, desc=f"{cfg.baseline.name} {cfg.env.name}", unit="frames")
    timings: dict[str, float] = defaultdict(float)
    last_eval, result, start_wall, tick = {}, {}, time.perf_counter(), time.perf_counter()

    for batch in collector:  # one epoch: collect -> store -> SAC updates -> reward models -> eval -> checkpoint
        keep_num_threads(cfg)  # the collector's closing of the env at total_frames resets it
        timings["collect"] += time.perf_counter() - tick - pipeline.timings["label"]
        replay_buffer.extend(batch.reshape(-1))
        frames_done += batch.numel()
        epoch += 1
        metrics = batch_metrics(batch, pipeline, task)

        t0 = time.perf_counter()
        if frames_done >= cfg.collector.init_random_frames and num_updates:  # after the random warm-up
            sac_metrics, sample = updater.update(
                replay_buffer, num_updates, on_batch=pipeline.on_sac_batch, epoch=epoch
            )
            metrics.update(sac_metrics)
            if pipeline.placement == "replay_buffer":
                metrics["train/learned_reward"] = float(sample["next", "reward"].mean())
        timings["sac_update"] += time.perf_counter() - t0
        collector.update_policy_weights_()

        metrics.update(pipeline.step(epoch - 1))  # meta-NML / VICE / DDL training on their schedules
        pipeline.after_update()  # refresh: relabel the stored rewards with the models just trained

        if epoch % cfg.eval.every_epochs == 0 or frames_done >= total_frames:
            last_eval = evaluate(
                cfg, actor, eval_env, task, pipeline, replay_buffer, logger, timings, pictures_dir, epoch, frames_done
            )
            metrics.update(last_eval)
        if epoch % cfg.checkpoint.every_epochs == 0 or frames_done >= total_frames:
            t0 = time.perf_counter()
            save_checkpoint(
                ckpt_dir,
                run_state(updater, pipeline, task, success_examples, epoch, frames_done, cfg),
                replay_buffer,
                step=epoch,
                preserve=cfg.checkpoint.get("snapshot_epochs") or (),
            )
            timings["checkpoint"] += time.perf_counter() - t0
        for key, value in pipeline.pop_timings().items():
            timings[key] += value
        metrics.update({f"time/{k}": v for k, v in timings.items()})
        metrics["time/fps"] = (frames_done - start_frames) / max(time.perf_counter() - start_wall, 1e-9)
        metrics["sys/rss_mb"] = resident_memory_mb()
        metrics["sys/torch_threads"] = torch.get_num_threads()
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
