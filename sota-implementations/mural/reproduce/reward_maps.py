"""Fig. 11/12 and Fig. 13 of the appendix: reward maps of the zigzag maze from one dataset.

    python sota-implementations/mural/reproduce/reward_maps.py                 # full mode, about 10 min on 1 core
    python sota-implementations/mural/reproduce/reward_maps.py --fast --out /tmp/maps

The data stands in for a MURAL run that has explored the first corridor and the top of the middle one: 4000
visited states drawn uniformly from the free space at maze distance >= 9 from the goal, and 150 goal examples.

* Fig. 11/12: meta-NML rewards after 1, 2, 5 and 10 test-time SGD steps next to the idealized NML (exact tabular
  CNML on a 16x16 grid, Theorem 1), and the mean absolute difference per step to the MLE (the unadapted network)
  and to the idealized NML.
* Fig. 13: MLE trained to convergence, MLE with regularisation (weight decay, mixup) and early stopping, idealized
  NML, meta-NML (1 step).

Writes ``reward_maps_fig11_12.png``, ``reward_maps_fig13.png`` and ``reward_maps.csv`` (one row per map: mean
reward on visited states, on the unvisited frontier (maze distance 6-9) and near the goal (< 3), and the per-step
differences) under ``--out`` (default ``docs/results/reproduce``).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from torchrl_mural.data import GridDiscretizer  # noqa: E402
from torchrl_mural.envs import PointMazeEnv  # noqa: E402
from torchrl_mural.nml import MetaNML, MLEClassifier, TabularCNML  # noqa: E402
from torchrl_mural.nml.meta_nml import EARLIER_DEFAULTS  # noqa: E402
from torchrl_mural.plotting import draw_maze, state_grid  # noqa: E402

REPO = Path(__file__).resolve().parents[3]


def zigzag_data(num_visited: int, seed: int = 0):
    """Visited states (free space, maze distance >= 9) and regions to score them on, as true positions."""
    g = torch.Generator().manual_seed(seed)
    env = PointMazeEnv("zigzag")
    xy = torch.rand(40 * num_visited, 2, generator=g) * 8 - 4
    xy = xy[~env.is_in_wall(xy)]
    d = env.maze_distance(xy)
    regions = {
        "visited": xy[d >= 9.0][:num_visited],
        "frontier": xy[(d >= 6.0) & (d < 9.0)][:1000],
        "near_goal": xy[d < 3.0][:1000],
    }
    positives = env.goal_example_positions(150, generator=g)
    return env, regions, positives


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="tiny networks and budgets (a test, not the figure)")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "results" / "reproduce")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_flush_denormal(True)
    torch.manual_seed(args.seed)
    hidden = (32, 32) if args.fast else (512, 512)
    meta_steps = (20, 2, 2) if args.fast else (160, 16, 10)  # initial fit, later fits, number of later fits
    mle_steps = 200 if args.fast else 20_000
    start = time.perf_counter()

    env, regions, pos_xy = zigzag_data(500 if args.fast else 4000, args.seed)
    visited, positives = env.observe(regions["visited"]), env.observe(pos_xy)
    grid_xy = state_grid("zigzag", 24 if args.fast else 40)
    maps: dict[str, callable] = {}

    tab = TabularCNML(discretizer=GridDiscretizer([-4.0, -4.0], [4.0, 4.0], 16)).fit(positives, visited)
    maps["idealized NML (16x16 counts)"] = tab.p_success
    converged = MLEClassifier(2, hidden_sizes=hidden, lr=1e-3, weight_decay=0.0, mixup_alpha=0.0, batch_size=256)
    converged.fit(positives, visited, num_steps=mle_steps)
    maps["MLE, trained to convergence"] = converged.p_success
    early = MLEClassifier(2, hidden_sizes=hidden, lr=1e-4, weight_decay=5e-3, mixup_alpha=1.0, batch_size=128)
    early.fit(positives, visited, num_steps=max(1, mle_steps // 40))
    maps["MLE, regularised + early stopping"] = early.p_success

    # The figure's setting: the authors' inner step and visited-state queries (our library defaults differ since
    # issue 18; with inner step 0.1 the first step already lands where the figure's 10 steps do).
    meta = MetaNML(
        2,
        **{**EARLIER_DEFAULTS, "hidden_sizes": hidden},
        num_pool_positives=1024,
        inner_lr=0.01,
        queries_from="negatives",
    )
    meta.fit(positives, visited, num_steps=meta_steps[0])
    for _ in range(meta_steps[2]):
        meta.fit(positives, visited, num_steps=meta_steps[1])
    steps = (1, 2, 5, 10)

    def meta_at(k):
        def fn(x):
            meta.adapt_steps = k
            try:
                return meta.p_success(x)
            finally:
                meta.adapt_steps = 1

        return fn

    for k in steps:
        maps[f"meta-NML, {k} step{'s' if k > 1 else ''}"] = meta_at(k)

    rows = []
    with torch.no_grad():
        grid_obs = env.observe(grid_xy)
        values = {name: fn(grid_obs) for name, fn in maps.items()}
        mle_grid = meta.p_mle(grid_obs)
        ideal = values["idealized NML (16x16 counts)"]
        free = ~env.is_in_wall(grid_xy)
        for name, fn in maps.items():
            row = {"map": name}
            for region, xy in regions.items():  # (the visited states: a 1000-state subsample, for time)
                row[f"mean_{region}"] = round(float(fn(env.observe(xy[:1000])).mean()), 4)
            row["abs_diff_to_mle"] = round(float((values[name] - mle_grid).abs()[free].mean()), 4)
            row["abs_diff_to_idealized"] = round(float((values[name] - ideal).abs()[free].mean()), 4)
            rows.append(row)

    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "reward_maps.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

    def panel(names, path, title):
        fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.9))
        for ax, name in zip(axes, names):
            draw_maze("zigzag", ax=ax, heatmap=values[name], heatmap_label="p(success)", title=name)
            ax.scatter(*regions["visited"][:400].T, s=1, c="white", alpha=0.4)
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(path, dpi=80)
        plt.close(fig)

    panel(
        ["idealized NML (16x16 counts)", *[f"meta-NML, {k} step{'s' if k > 1 else ''}" for k in steps]],
        args.out / "reward_maps_fig11_12.png",
        "Fig. 11/12: meta-NML after 1, 2, 5, 10 test-time steps vs idealized NML",
    )
    panel(
        [
            "MLE, trained to convergence",
            "MLE, regularised + early stopping",
            "idealized NML (16x16 counts)",
            "meta-NML, 1 step",
        ],
        args.out / "reward_maps_fig13.png",
        "Fig. 13: four reward maps from the same data",
    )
    seconds = time.perf_counter() - start
    print(f"{len(rows)} maps in {seconds:.0f} s -> {args.out}")
    for row in rows:
        print(row)
    return {"rows": rows, "seconds": seconds}


if __name__ == "__main__":
    main()
