"""Fig. 14/17/18 of the appendix: the double-sided maze with hidden sparse rewards, MURAL vs VICE vs SAC-sparse.

    python sota-implementations/mural/reproduce/hidden_rewards.py                  # 3 x 50k steps, ~30 min on 2 cores
    python sota-implementations/mural/reproduce/hidden_rewards.py --fast --out /tmp/hr
    python sota-implementations/mural/reproduce/hidden_rewards.py --committed      # the committed runs (issue 38)

The agent starts in the middle of the double-sided maze; the goal examples lie on the far left; five hidden sparse
rewards (+1 within 0.3 of each centre) lie on the right, closer to the start (appendix A.5.2). The env pays them
on top of the learned reward (``env.add_env_reward``: the authors' released kwargs never passed them on). Each
method trains with the cpu preset (and ``--overrides``) for ``--frames`` env steps into ``--runs`` (resumable:
finished runs are skipped); with ``--committed [DIR]`` nothing trains: the runs are the copies in
``DIR/<method>/seed<k>/`` (default ``docs/results/exploration/double_sided_maze``, written by ``exploration.py``)
and the outputs go to DIR. Writes:

* ``hidden_rewards_fig14.png``: the env's return (goal + hidden rewards) per env and epoch of 100 steps, in the
  training episodes and in the deterministic evaluation episodes, over env steps, one line per run;
* ``hidden_rewards_fig18.png``: visitation over training, per method (its first seed), in thirds of its training
  states, with the goal examples (left) and the hidden reward regions (right, circled) (Fig. 17 is the layout);
* ``hidden_rewards.csv``: per method and seed, the hidden-reward steps collected in training, the mean env return
  of the last fifth of training and of the last 3 evaluations, the closest maze distance of a training state to the
  hidden rewards' centre, and the share of training states right of the start in each third (a committed copy keeps
  a random tenth of its states: the distance and shares come from that subsample, the steps from the per-epoch
  metrics).
"""

from __future__ import annotations

from pathlib import Path

import method_runs as mr
import torch

FOLDERS = {"MURAL": "mural", "VICE": "vice", "SAC-sparse": "sac_sparse"}  # label -> baseline and method folder
COMMITTED = mr.REPO / "docs" / "results" / "exploration" / "double_sided_maze"


def closest_to_hidden(positions: torch.Tensor, layout) -> float:
    """The smallest maze distance of ``positions`` to the centre of the hidden rewards (itself one of them)."""
    from torchrl_mural.envs.geometry import GeodesicDistance

    centre = torch.as_tensor(layout.hidden_goals, dtype=torch.float64).mean(0)
    geo = GeodesicDistance(layout.wall_boxes(torch.float64), tuple(centre.tolist()), layout.boundary)
    return float(geo(positions.to(torch.float64)).min())


def hidden_reward_steps(metrics: list[dict], positions: torch.Tensor, every: int, layout) -> int | None:
    """Training steps spent inside a hidden reward region: from the per-epoch ``train/hidden_share`` where the run
    logged it, else counted in ``positions`` when they are every stored state (``every == 1``); ``None`` for a
    subsample of a run without the metric (a count there would be an estimate)."""
    if all("train/hidden_share" in r for r in metrics):
        frames = [0] + [r["frames"] for r in metrics]
        return round(sum(r["train/hidden_share"] * (b - a) for r, a, b in zip(metrics, frames, frames[1:])))
    if every != 1:
        return None
    gap = torch.linalg.vector_norm(positions.unsqueeze(-2) - torch.as_tensor(layout.hidden_goals), dim=-1).amin(-1)
    return int((gap < layout.hidden_goal_radius).sum())


def main(argv=None) -> list[dict]:
    parser = mr.arg_parser(__doc__, "runs_hidden_rewards")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--committed", type=Path, nargs="?", const=COMMITTED, default=None, help="read these runs")
    args = parser.parse_args(argv)
    if args.committed and (args.fast or args.runs or args.overrides):
        parser.error("--committed reads the runs in its folder: it takes no --fast, --runs or --overrides")
    from torchrl_mural.envs import PointMazeEnv

    runs, out = (mr.committed_runs(args.committed, FOLDERS), args.committed) if args.committed else (None, args.out)
    layout = PointMazeEnv("double_sided").layout
    rows, series, positions, frames = [], {}, {}, {}
    for label, seed, run_dir in runs or mr.train_each(args, "double_sided_maze", FOLDERS, "runs_hidden_rewards"):
        metrics, (pos, every) = mr.read_metrics(run_dir), mr.run_positions(run_dir)
        positions.setdefault(label, pos)
        frames.setdefault(label, metrics[-1]["frames"])
        series[f"{label} seed {seed}"] = metrics
        env_returns = [r["train/env_return"] for r in metrics]
        tail = env_returns[-max(1, len(env_returns) // 5) :]
        _, eval_returns = mr.curve(metrics, "eval/env_return")
        thirds = [pos[i * len(pos) // 3 : (i + 1) * len(pos) // 3] for i in range(3)]
        rows.append(
            {
                "method": label,
                "seed": seed,
                "frames": metrics[-1]["frames"],
                "hidden_reward_steps": hidden_reward_steps(metrics, pos, every, layout),
                "closest_to_hidden": round(closest_to_hidden(pos, layout), 3),
                "env_return_last_fifth": round(sum(tail) / len(tail), 3),
                "eval_env_return_last3": round(sum(eval_returns[-3:]) / len(eval_returns[-3:]), 3),
                **{
                    f"right_share_third{i + 1}": round(float((t[:, 0] > layout.start[0]).float().mean()), 3)
                    for i, t in enumerate(thirds)
                },
                "train_seconds": mr.train_seconds(metrics),
            }
        )
    mr.plot_two_panels(
        series,
        ("train/env_return", "eval/env_return"),
        ("env return per 100 steps, training", "env return per 100 steps, evaluation"),
        "Fig. 14: double-sided maze with hidden sparse rewards (goal + hidden rewards)",
        out / "hidden_rewards_fig14.png",
    )
    goals = PointMazeEnv("double_sided").goal_examples(150)
    mr.plot_visitation_over_training(
        positions, "double_sided", out / "hidden_rewards_fig18.png", goal_examples=goals, frames=frames
    )  # the maze drawing circles the hidden rewards
    return mr.write_rows(rows, out / "hidden_rewards.csv")


if __name__ == "__main__":
    main()
