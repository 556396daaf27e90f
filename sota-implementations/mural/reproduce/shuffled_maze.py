"""Fig. 16 of the appendix: the discretized, shuffled 16x16 zigzag maze, MURAL vs VICE vs SAC-sparse.

    python sota-implementations/mural/reproduce/shuffled_maze.py                  # 3 x 50k steps, ~30 min on 2 cores
    python sota-implementations/mural/reproduce/shuffled_maze.py --fast --out /tmp/sm
    python sota-implementations/mural/reproduce/shuffled_maze.py --committed      # the committed runs (issue 38)

Observations are the zigzag maze's positions binned to a 16x16 grid whose 256 cells are shuffled by one seeded
permutation (``env=shuffled_zigzag_maze``, appendix A.5.1): nearby observations are no longer nearby states, so a
classifier cannot generalise from the goal examples, and MURAL's count-like bonus is what is left. Each method
trains with the cpu preset (and ``--overrides``) for ``--frames`` env steps into ``--runs`` (resumable: finished
runs are skipped); with ``--committed [DIR]`` nothing trains: the runs are the copies in ``DIR/<method>/seed<k>/``
(default ``docs/results/exploration/shuffled_zigzag_maze``, written by ``exploration.py``) and the outputs go to
DIR. Writes:

* ``shuffled_maze_fig16.png``: eval success rate and final maze distance over env steps, one line per run;
* ``shuffled_maze_visitation.png``: visitation over training (true positions), in thirds, per method (first seed);
* ``shuffled_maze.csv``: per method and seed, best, last and last-3 mean eval success, best and last final
  distance, the closest maze distance to the goal of any training state (of a random tenth in a committed copy), the
  largest share of successful training steps in an epoch.
"""

from __future__ import annotations

from pathlib import Path

import method_runs as mr

FOLDERS = {"MURAL": "mural", "VICE": "vice", "SAC-sparse": "sac_sparse"}  # label -> baseline and method folder
COMMITTED = mr.REPO / "docs" / "results" / "exploration" / "shuffled_zigzag_maze"


def main(argv=None) -> list[dict]:
    parser = mr.arg_parser(__doc__, "runs_shuffled_maze")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--committed", type=Path, nargs="?", const=COMMITTED, default=None, help="read these runs")
    args = parser.parse_args(argv)
    if args.committed and (args.fast or args.runs or args.overrides):
        parser.error("--committed reads the runs in its folder: it takes no --fast, --runs or --overrides")
    from torchrl_mural.envs import PointMazeEnv

    runs, out = (mr.committed_runs(args.committed, FOLDERS), args.committed) if args.committed else (None, args.out)
    maze = PointMazeEnv("zigzag")
    rows, series, positions, frames = [], {}, {}, {}
    for label, seed, run_dir in runs or mr.train_each(args, "shuffled_zigzag_maze", FOLDERS, "runs_shuffled_maze"):
        metrics, (pos, _) = mr.read_metrics(run_dir), mr.run_positions(run_dir)
        series[f"{label} seed {seed}"] = metrics
        positions.setdefault(label, pos)
        frames.setdefault(label, metrics[-1]["frames"])
        _, success = mr.curve(metrics, "eval/success_rate")
        rows.append(
            {
                "method": label,
                "seed": seed,
                **mr.eval_summary(metrics),
                "success_last3": round(sum(success[-3:]) / len(success[-3:]), 3),
                "closest_in_training": round(float(maze.maze_distance(pos).min()), 3),
            }
        )
    mr.plot_two_panels(
        series,
        ("eval/success_rate", "eval/final_distance"),
        ("eval success rate", "eval final maze distance"),
        "Fig. 16: shuffled 16x16 zigzag maze",
        out / "shuffled_maze_fig16.png",
    )
    mr.plot_visitation_over_training(positions, "zigzag", out / "shuffled_maze_visitation.png", frames=frames)
    return mr.write_rows(rows, out / "shuffled_maze.csv")


if __name__ == "__main__":
    main()
