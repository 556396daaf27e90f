"""Roll out random-action episodes in a point maze and save pictures of the layout and the rollout.

A first look at the environments while the MURAL training script is being built:

    python sota-implementations/mural/maze_demo.py --layout zigzag --out runs/maze_demo
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from torchrl_mural.envs import PointMazeEnv, available_layouts
from torchrl_mural.plotting import draw_maze, save_figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layout", default="zigzag", choices=available_layouts())
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/maze_demo")
    args = parser.parse_args()

    torch.manual_seed(args.seed)
    env = PointMazeEnv(args.layout, batch_size=[args.num_envs], seed=args.seed)
    rollout = env.rollout(env.max_episode_steps)
    positions = torch.cat([rollout["position"][:, :1], rollout["next", "position"]], dim=1)
    out = Path(args.out)
    layout_png = save_figure(
        draw_maze(
            env.layout,
            goal_examples=env.goal_example_positions(150),
            heatmap=env.maze_distance,
            heatmap_label="maze distance to goal",
            title=f"{args.layout}: layout and maze distance",
        ),
        out / f"{args.layout}_layout.png",
    )
    rollout_png = save_figure(
        draw_maze(env.layout, trajectories=positions, title=f"{args.layout}: {args.num_envs} random episodes"),
        out / f"{args.layout}_rollout.png",
    )
    final = rollout["next", "maze_distance"][:, -1, 0]
    print(f"final maze distance per episode: {[round(v, 2) for v in final.tolist()]}")
    print(f"success rate: {rollout['next', 'success'][:, -1].float().mean().item():.2f}")
    print(f"pictures: {layout_png} {rollout_png}")


if __name__ == "__main__":
    main()
