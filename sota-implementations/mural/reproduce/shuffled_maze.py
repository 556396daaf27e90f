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

import method_runs as mr

METHODS = {"MURAL": ["baseline=mural"], "VICE": ["baseline=vice"], "SAC-sparse": ["baseline=sac_sparse"]}


def main(argv=None) -> list[dict]:
    parser = mr.arg_parser(__doc__, "runs_shuffled_maze")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = parser.parse_args(argv)
    runs = args.runs or args.out / "runs_shuffled_maze"
    preset, frames = mr.budget(args)
    from torchrl_mural.envs import PointMazeEnv

    maze = PointMazeEnv("zigzag")
    rows, series, positions = [], {}, {}
    for label, method in METHODS.items():
        for seed in args.seeds:
            run_dir = runs / f"{method[0].split('=')[1]}_seed{seed}"
            overrides = ["env=shuffled_zigzag_maze", *method, *preset, f"seed={seed}", "logger=csv", *args.overrides]
            metrics = mr.run_method(run_dir, overrides, frames)
            series[f"{label} seed {seed}"] = metrics
            pos = mr.buffer_positions(run_dir)
            positions.setdefault(label, pos)
            rows.append(
                {
                    "method": label,
                    "seed": seed,
                    **mr.eval_summary(metrics),
                    "closest_in_training": round(float(maze.maze_distance(pos).min()), 3),
                }
            )
    mr.plot_two_panels(
        series,
        ("eval/success_rate", "eval/final_distance"),
        ("eval success rate", "eval final maze distance"),
        "Fig. 16: shuffled 16x16 zigzag maze",
        args.out / "shuffled_maze_fig16.png",
    )
    mr.plot_visitation_over_training(positions, "zigzag", args.out / "shuffled_maze_visitation.png")
    return mr.write_rows(rows, args.out / "shuffled_maze.csv")


if __name__ == "__main__":
    main()
