"""Fig. 14/17/18 of the appendix: the double-sided maze with hidden sparse rewards, MURAL vs VICE vs SAC-sparse.

    python sota-implementations/mural/reproduce/hidden_rewards.py                  # 3 x 50k steps, ~30 min on 2 cores
    python sota-implementations/mural/reproduce/hidden_rewards.py --fast --out /tmp/hr

The agent starts in the middle of the double-sided maze; the goal examples lie on the far left; five hidden sparse
rewards (+1 within 0.3 of each centre) lie on the right, closer to the start (appendix A.5.2). The env pays them
on top of the learned reward (``env.add_env_reward``: the authors' released kwargs never passed them on). Each
method trains with the cpu preset (and ``--overrides``) for ``--frames`` env steps. Writes under ``--out``:

* ``hidden_rewards_fig14.png``: the env's return (goal + hidden rewards) of the training episodes per method,
  summed per env and epoch of 100 steps, over env steps, and the closest approach of each epoch's training
  states to the hidden rewards (maze distance to their centre, through the maze);
* ``hidden_rewards_fig18.png``: visitation over training, per method, in thirds of its training states, with
  the goal examples (left) and the hidden reward regions (right, circled) (Fig. 17 is the layout itself);
* ``hidden_rewards.csv``: per method and seed, hidden-reward steps collected, mean env return of the last fifth
  of training, and the share of training states right of the start in each third.

Runs go to ``--runs`` (resumable: finished runs are skipped).
"""

from __future__ import annotations

import method_runs as mr
import torch

METHODS = {"MURAL": ["baseline=mural"], "VICE": ["baseline=vice"], "SAC-sparse": ["baseline=sac_sparse"]}


def closest_per_epoch(positions: torch.Tensor, layout, epochs: int) -> list[float]:
    """Per epoch (consecutive equal chunks of the stored states), the smallest maze distance to the centre of the
    hidden rewards (itself one of them)."""
    from torchrl_mural.envs.geometry import GeodesicDistance

    hidden = torch.as_tensor(layout.hidden_goals, dtype=torch.float64)
    centre = hidden.mean(0)
    geo = GeodesicDistance(layout.wall_boxes(torch.float64), tuple(centre.tolist()), layout.boundary)
    dist = geo(positions.to(torch.float64))
    return [float(chunk.min()) for chunk in dist.chunk(epochs)]


def main(argv=None) -> list[dict]:
    parser = mr.arg_parser(__doc__, "runs_hidden_rewards")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = parser.parse_args(argv)
    from torchrl_mural.envs import PointMazeEnv

    runs = args.runs or args.out / "runs_hidden_rewards"
    preset, frames = mr.budget(args)
    layout = PointMazeEnv("double_sided").layout
    start_x = layout.start[0]
    rows, series, positions = [], {}, {}
    for label, method in METHODS.items():
        for seed in args.seeds:
            run_dir = runs / f"{method[0].split('=')[1]}_seed{seed}"
            overrides = ["env=double_sided_maze", *method, *preset, f"seed={seed}", "logger=csv", *args.overrides]
            metrics = mr.run_method(run_dir, overrides, frames)
            pos = mr.buffer_positions(run_dir)
            positions.setdefault(label, pos)
            series[f"{label} seed {seed}"] = [
                dict(r, closest_to_hidden=c) for r, c in zip(metrics, closest_per_epoch(pos, layout, len(metrics)))
            ]
            env_returns = [r["train/env_return"] for r in metrics]
            tail = env_returns[-max(1, len(env_returns) // 5) :]
            n = pos.shape[0]
            thirds = [pos[i * n // 3 : (i + 1) * n // 3] for i in range(3)]
            hidden = torch.as_tensor(layout.hidden_goals)
            gap = torch.linalg.vector_norm(pos.unsqueeze(-2) - hidden, dim=-1).amin(-1)
            rows.append(
                {
                    "method": label,
                    "seed": seed,
                    "frames": metrics[-1]["frames"],
                    "hidden_reward_steps": int((gap < layout.hidden_goal_radius).sum()),
                    "closest_to_hidden": round(min(r["closest_to_hidden"] for r in series[f"{label} seed {seed}"]), 3),
                    "env_return_last_fifth": round(sum(tail) / len(tail), 3),
                    **{
                        f"right_share_third{i + 1}": round(float((t[:, 0] > start_x).float().mean()), 3)
                        for i, t in enumerate(thirds)
                    },
                    "train_seconds": mr.train_seconds(metrics),
                }
            )
    mr.plot_two_panels(
        series,
        ("train/env_return", "closest_to_hidden"),
        ("env return per 100 steps (goal + hidden)", "closest maze distance to the hidden rewards"),
        "Fig. 14: double-sided maze with hidden sparse rewards (training episodes)",
        args.out / "hidden_rewards_fig14.png",
        hlines=(None, layout.hidden_goal_radius),
    )  # below it: inside the central hidden reward

    goals = PointMazeEnv("double_sided").goal_examples(150)
    mr.plot_visitation_over_training(
        positions, "double_sided", args.out / "hidden_rewards_fig18.png", goal_examples=goals
    )  # the maze drawing circles the hidden rewards
    return mr.write_rows(rows, args.out / "hidden_rewards.csv")


if __name__ == "__main__":
    main()
