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

from pathlib import Path

import method_runs as mr


def stale_gap(run_dir: Path) -> float:
    """Mean |stored reward - current classifier's reward| over the checkpointed buffer."""
    import torch
    from omegaconf import OmegaConf
    from torchrl.data import LazyTensorStorage

    from torchrl_mural.training import latest_checkpoint, load_checkpoint

    from torchrl_mural import builders

    state = load_checkpoint(run_dir / "checkpoint")
    cfg = OmegaConf.create(state["config"])  # the run's resolved config (with its preset's classifier values)
    storage = LazyTensorStorage(cfg.replay_buffer.size)
    storage.loads(latest_checkpoint(run_dir / "checkpoint") / "replay_buffer" / "storage")
    data = storage[: len(storage)]
    env = builders.make_env(cfg, batch_size=1, seed=0)
    classifier = builders.make_classifier(cfg, env)
    classifier.load_state_dict(state["classifier"])
    transforms = builders.make_reward_transforms(cfg, classifier, env)
    stored = data["next", "reward"].clone()
    with torch.no_grad():
        for t in transforms:
            data = t.forward(data)
    return float((stored - data["next", "reward"]).abs().mean())


def main(argv=None) -> list[dict]:
    parser = mr.arg_parser(__doc__, "runs_reward_placement")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--placements", nargs="+", default=["collector", "refresh"], choices=["collector", "refresh", "replay_buffer"]
    )
    args = parser.parse_args(argv)
    runs = args.runs or args.out / "runs_reward_placement"
    preset, frames = mr.budget(args)
    rows, series = [], {}
    for placement in args.placements:
        run_dir = runs / f"mural_{placement}_seed{args.seed}"
        overrides = [
            "env=zigzag_maze",
            "baseline=mural",
            f"baseline.reward_placement={placement}",
            *preset,
            f"seed={args.seed}",
            "logger=csv",
            *args.overrides,
        ]
        metrics = mr.run_method(run_dir, overrides, frames)
        series[placement] = metrics
        _, success = mr.curve(metrics, "eval/success_rate")
        _, distance = mr.curve(metrics, "eval/final_distance")
        later = metrics[1:] or metrics  # the first epoch holds the warm-up and the initial meta-training
        rows.append(
            {
                "placement": placement,
                "seed": args.seed,
                "frames": metrics[-1]["frames"],
                "best_eval_success": max(success),
                "last_eval_success": success[-1],
                "best_eval_distance": round(min(distance), 3),
                "last_eval_distance": round(distance[-1], 3),
                "label_s_per_epoch": round(sum(r["time/label"] for r in later) / len(later), 3),
                "total_s_per_epoch": round(mr.train_seconds(later) / len(later), 2),
                "stale_reward_gap": round(stale_gap(run_dir), 4),
            }
        )
    mr.plot_two_panels(
        series,
        ("eval/final_distance", "train/learned_reward"),
        ("eval final maze distance", "mean reward SAC trained on"),
        "MURAL rewards: collection-time (the authors') vs relabelled, zigzag maze",
        args.out / "reward_placement.png",
    )
    return mr.write_rows(rows, args.out / "reward_placement.csv")


if __name__ == "__main__":
    main()
