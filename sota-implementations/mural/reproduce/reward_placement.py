"""Beyond the paper: MURAL with collection-time (the authors') vs relabelled rewards on the zigzag maze.

    python sota-implementations/mural/reproduce/reward_placement.py                # 2 x 50k steps, ~20 min on 2 cores
    python sota-implementations/mural/reproduce/reward_placement.py --fast --out /tmp/rp

The authors compute each MURAL reward once, when the state is collected, and never refresh it; VICE relabels every
batch. With batched meta-NML relabelling is affordable: ``baseline.reward_placement=collector`` (the authors) vs
``refresh`` (our default: new states labelled at collection, the whole buffer relabelled after each meta-NML
update), optionally ``replay_buffer`` (every SAC batch relabelled; ``--placements``). Same seed, cpu preset and
``--overrides`` for each. Writes under ``--out``:

* ``reward_placement.png``: eval final maze distance and the mean reward SAC trained on, over env steps;
* ``reward_placement.csv``: per placement, best / last eval success and distance, the seconds per epoch spent on
  reward labelling and in total, and the gap between the stored rewards and the current classifier's at the end
  (``stale_reward_gap``: mean |stored - current| over the buffer).

Runs go to ``--runs`` (resumable: finished runs are skipped).
"""
from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import matplotlib.pyplot as plt
import method_runs as mr


def stale_gap(run_dir: Path) -> float:
    """Mean |stored reward - current classifier's reward| over the checkpointed buffer."""
    import torch
    from omegaconf import OmegaConf
    from torchrl.data import LazyTensorStorage

    from torchrl_mural.training import latest_checkpoint, load_checkpoint

    import mural
    import utils

    cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    storage = LazyTensorStorage(cfg.replay_buffer.size)
    storage.loads(latest_checkpoint(run_dir / "checkpoint") / "replay_buffer" / "storage")
    data = storage[: len(storage)]
    env = utils.make_env(cfg, batch_size=1, seed=0)
    classifier = utils.make_classifier(cfg, env)
    mural.load_classifier_state(classifier, load_checkpoint(run_dir / "checkpoint")["classifier"])
    transforms = utils.make_reward_transforms(cfg, classifier, env)
    stored = data["next", "reward"].clone()
    with torch.no_grad():
        for t in transforms:
            data = t.forward(data)
    return float((stored - data["next", "reward"]).abs().mean())


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="smoke-sized runs (a test, not the figure)")
    parser.add_argument("--out", type=Path, default=mr.REPO / "docs" / "results" / "reproduce")
    parser.add_argument("--runs", type=Path, default=None, help="run folders (default: <out>/runs_reward_placement)")
    parser.add_argument("--frames", type=int, default=50_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--placements", nargs="+", default=["collector", "refresh"],
                        choices=["collector", "refresh", "replay_buffer"])
    parser.add_argument("--overrides", nargs="*", default=[], help="extra Hydra overrides for every run")
    args = parser.parse_args(argv)
    runs = args.runs or args.out / "runs_reward_placement"
    preset = ["preset=smoke"] if args.fast else ["preset=cpu"]
    frames = 600 if args.fast else args.frames
    rows, series = [], {}
    for placement in args.placements:
        run_dir = runs / f"mural_{placement}_seed{args.seed}"
        overrides = ["env=zigzag_maze", "baseline=mural", f"baseline.reward_placement={placement}", *preset,
                     f"seed={args.seed}", "logger=csv", *args.overrides]
        mr.run_method(run_dir, overrides, frames, log=run_dir / "train.log")
        metrics = mr.read_metrics(run_dir)
        series[placement] = metrics
        _, success = mr.curve(metrics, "eval/success_rate")
        _, distance = mr.curve(metrics, "eval/final_distance")
        later = metrics[1:] or metrics  # the first epoch holds the warm-up and the initial meta-training
        rows.append({
            "placement": placement, "seed": args.seed, "frames": metrics[-1]["frames"],
            "best_eval_success": max(success), "last_eval_success": success[-1],
            "best_eval_distance": round(min(distance), 3), "last_eval_distance": round(distance[-1], 3),
            "label_s_per_epoch": round(sum(r["time/label"] for r in later) / len(later), 3),
            "total_s_per_epoch": round(mr.train_seconds(later) / len(later), 2),
            "stale_reward_gap": round(stale_gap(run_dir), 4),
        })
    args.out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for placement, metrics in series.items():
        axes[0].plot(*mr.curve(metrics, "eval/final_distance"), label=placement)
        axes[1].plot(*mr.curve(metrics, "train/learned_reward"), label=placement)
    axes[0].set_ylabel("eval final maze distance")
    axes[1].set_ylabel("mean reward SAC trained on")
    for ax in axes:
        ax.set_xlabel("env steps")
    axes[0].legend(loc="upper center", bbox_to_anchor=(1.1, -0.18), ncol=3, fontsize=8)
    fig.suptitle("MURAL rewards: collection-time (the authors') vs relabelled, zigzag maze")
    fig.tight_layout()
    fig.savefig(args.out / "reward_placement.png", dpi=100)
    plt.close(fig)
    with open(args.out / "reward_placement.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    for r in rows:
        print(r)
    print(f"written to {args.out} at {time.strftime('%Y-%m-%d %H:%M:%S')}")
    return rows


if __name__ == "__main__":
    main()
