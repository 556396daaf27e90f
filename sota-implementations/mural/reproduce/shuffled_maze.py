"""Fig. 16 of the appendix: the discretized, shuffled 16x16 zigzag maze, MURAL vs VICE vs SAC-sparse.

    python sota-implementations/mural/reproduce/shuffled_maze.py                  # 3 x 50k steps, ~30 min on 2 cores
    python sota-implementations/mural/reproduce/shuffled_maze.py --fast --out /tmp/sm

Observations are the zigzag maze's positions binned to a 16x16 grid whose 256 cells are shuffled by one seeded
permutation (``env=shuffled_zigzag_maze``, appendix A.5.1): nearby observations are no longer nearby states, so a
classifier cannot generalise from the goal examples, and MURAL's count-like bonus is what is left. Each method
trains with the cpu preset (and ``--overrides``) for ``--frames`` env steps. Writes under ``--out``:

* ``shuffled_maze_fig16.png``: eval success rate and final maze distance over env steps, per method;
* ``shuffled_maze_visitation.png``: visitation over training (true positions), in thirds, per method;
* ``shuffled_maze.csv``: per method and seed, best and last eval success, best and last final distance, the
  closest maze distance to the goal of any training state, the largest share of successful training steps in an
  epoch.

Runs go to ``--runs`` (resumable: finished runs are skipped).
"""
from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import matplotlib.pyplot as plt
import method_runs as mr

METHODS = {"MURAL": ["baseline=mural"], "VICE": ["baseline=vice"], "SAC-sparse": ["baseline=sac_sparse"]}


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="smoke-sized runs (a test, not the figure)")
    parser.add_argument("--out", type=Path, default=mr.REPO / "docs" / "results" / "reproduce")
    parser.add_argument("--runs", type=Path, default=None, help="run folders (default: <out>/runs_shuffled_maze)")
    parser.add_argument("--frames", type=int, default=50_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--overrides", nargs="*", default=[], help="extra Hydra overrides for every run")
    args = parser.parse_args(argv)
    runs = args.runs or args.out / "runs_shuffled_maze"
    preset = ["preset=smoke"] if args.fast else ["preset=cpu"]
    frames = 600 if args.fast else args.frames
    from torchrl_mural.envs import PointMazeEnv

    maze = PointMazeEnv("zigzag")
    rows, series, positions = [], {}, {}
    for label, method in METHODS.items():
        for seed in args.seeds:
            run_dir = runs / f"{method[0].split('=')[1]}_seed{seed}"
            overrides = ["env=shuffled_zigzag_maze", *method, *preset, f"seed={seed}", "logger=csv", *args.overrides]
            mr.run_method(run_dir, overrides, frames, log=run_dir / "train.log")
            metrics = mr.read_metrics(run_dir)
            series[f"{label} seed {seed}"] = metrics
            pos = mr.buffer_positions(run_dir)
            positions.setdefault(label, pos)
            _, success = mr.curve(metrics, "eval/success_rate")
            _, distance = mr.curve(metrics, "eval/final_distance")
            rows.append({
                "method": label, "seed": seed, "frames": metrics[-1]["frames"],
                "best_eval_success": max(success), "last_eval_success": success[-1],
                "best_final_distance": round(min(distance), 3), "last_final_distance": round(distance[-1], 3),
                "closest_in_training": round(float(maze.maze_distance(pos).min()), 3),
                "max_train_success": max(r["train/success_rate"] for r in metrics),
                "train_seconds": mr.train_seconds(metrics),
            })
    args.out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for label, metrics in series.items():
        for ax, key in zip(axes, ("eval/success_rate", "eval/final_distance")):
            ax.plot(*mr.curve(metrics, key), label=label)
    axes[0].set_ylabel("eval success rate")
    axes[1].set_ylabel("eval final maze distance")
    for ax in axes:
        ax.set_xlabel("env steps")
    axes[0].legend(loc="upper center", bbox_to_anchor=(1.1, -0.18), ncol=3, fontsize=8)
    fig.suptitle("Fig. 16: shuffled 16x16 zigzag maze")
    fig.tight_layout()
    fig.savefig(args.out / "shuffled_maze_fig16.png", dpi=100)
    plt.close(fig)
    mr.plot_visitation_over_training(positions, "zigzag", args.out / "shuffled_maze_visitation.png")
    with open(args.out / "shuffled_maze.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    for r in rows:
        print(r)
    print(f"written to {args.out} at {time.strftime('%Y-%m-%d %H:%M:%S')}")
    return rows


if __name__ == "__main__":
    main()
