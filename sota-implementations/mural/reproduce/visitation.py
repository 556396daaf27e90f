"""Fig. 8/15 of the appendix: state visitation over training and ground-truth distance curves, MURAL vs VICE.

    python sota-implementations/mural/reproduce/visitation.py                      # 2 x 50k steps, ~20 min on 2 cores
    python sota-implementations/mural/reproduce/visitation.py --env spiral_maze
    python sota-implementations/mural/reproduce/visitation.py --fast --out /tmp/vis

Trains MURAL and VICE on one point maze with the cpu preset (and ``--overrides``) for ``--frames`` env steps and
writes under ``--out``:

* ``visitation_<env>_fig8.png``: visitation over training (true positions of every stored transition), in thirds,
  one row per method, with the goal examples;
* ``visitation_<env>_fig15.png``: the eval episodes' final maze distance and the closest maze distance any training
  state of each epoch reached, over env steps;
* ``visitation_<env>.csv``: per method and seed, best / last eval final distance, the closest training state, the
  share of training states past the halfway point of the route (maze distance below half the start's).

Runs go to ``--runs`` (resumable: finished runs are skipped).
"""

from __future__ import annotations

import method_runs as mr
import torch

METHODS = {"MURAL": ["baseline=mural"], "VICE": ["baseline=vice"]}
MAZES = {"zigzag_maze": "zigzag", "spiral_maze": "spiral"}


def main(argv=None) -> list[dict]:
    parser = mr.arg_parser(__doc__, "runs_visitation_<env>")
    parser.add_argument("--env", choices=sorted(MAZES), default="zigzag_maze")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = parser.parse_args(argv)
    from torchrl_mural.envs import PointMazeEnv

    maze = PointMazeEnv(MAZES[args.env])
    start_distance = float(maze.maze_distance(torch.tensor([maze.layout.start]))[0])
    runs = args.runs or args.out / f"runs_visitation_{args.env}"
    preset, frames = mr.budget(args)
    rows, series, positions = [], {}, {}
    for label, method in METHODS.items():
        for seed in args.seeds:
            run_dir = runs / f"{method[0].split('=')[1]}_seed{seed}"
            overrides = [f"env={args.env}", *method, *preset, f"seed={seed}", "logger=csv", *args.overrides]
            metrics = mr.run_method(run_dir, overrides, frames)
            pos = mr.buffer_positions(run_dir)
            positions.setdefault(label, pos)
            dist = maze.maze_distance(pos)
            per_epoch = [float(c.min()) for c in dist.chunk(len(metrics))]
            series[f"{label} seed {seed}"] = [dict(r, closest_in_epoch=c) for r, c in zip(metrics, per_epoch)]
            _, final = mr.curve(metrics, "eval/final_distance")
            rows.append(
                {
                    "method": label,
                    "seed": seed,
                    "frames": metrics[-1]["frames"],
                    "best_eval_distance": round(min(final), 3),
                    "last_eval_distance": round(final[-1], 3),
                    "closest_in_training": round(float(dist.min()), 3),
                    "share_past_halfway": round(float((dist < start_distance / 2).float().mean()), 4),
                    "train_seconds": mr.train_seconds(metrics),
                }
            )
    args.out.mkdir(parents=True, exist_ok=True)
    mr.plot_visitation_over_training(
        positions, MAZES[args.env], args.out / f"visitation_{args.env}_fig8.png", goal_examples=maze.goal_examples(150)
    )
    success = maze.layout.success_distance
    mr.plot_two_panels(
        series,
        ("eval/final_distance", "closest_in_epoch"),
        ("eval final maze distance", "closest maze distance in the epoch's training states"),
        f"Fig. 15: ground-truth distance, {args.env}",
        args.out / f"visitation_{args.env}_fig15.png",
        hlines=(success, success),
    )
    return mr.write_rows(rows, args.out / f"visitation_{args.env}.csv")


if __name__ == "__main__":
    main()
