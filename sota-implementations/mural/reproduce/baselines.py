"""The six methods side by side on the zigzag and spiral mazes (issue 5; the paper's Fig. 5 maze panels).

    python sota-implementations/mural/reproduce/baselines.py          # 6 methods x 3 runs x 100k steps: ~6 h
    # runs are sequential, one torch thread each: to use 2 cores, start two with disjoint --methods on the same --runs
    python sota-implementations/mural/reproduce/baselines.py --fast --methods MURAL VICE --out /tmp/bl

Every method trains with the same SAC (the cpu preset with (128, 128) networks and one update per env step) and
the same env-step budget; only the reward differs. Per-method overrides (see ``METHODS``): MURAL with reward x10 and
inner step 0.1 (the most count-like meta-NML bonus, docs/experiments/zigzag-history.md "Second round"), VICE /
VICE + count / DDL with rewards refreshed by the current model once per epoch (cheaper than relabelling every
batch), VICE + RND and SAC-sparse with their defaults. Writes under ``--out``:

* ``baselines_curves.png``: eval success rate and final maze distance over env steps, one row per maze, one colour
  per method, one line style per seed;
* ``baselines.csv``: per method, maze and seed: best and last eval success, best and last eval final distance, the
  largest share of successful training steps in an epoch, the best epoch's mean end distance of its training
  episodes, and the run's wall time (sum of its phase timers).

Runs go to ``--runs`` as ``<baseline>_<env>_seed<s>`` (resumable: finished runs are skipped).
"""

from __future__ import annotations

import method_runs as mr  # first: it selects matplotlib's Agg backend
import matplotlib.pyplot as plt

# one SAC setting for every method: TorchRL's SACLoss at one update per env step, as the committed runs were made
COMMON = ["network.hidden_sizes=[128,128]", "optim.utd_ratio=1.0", "optim.loss=sac"]
METHODS = {
    "MURAL": ["baseline=mural", "baseline.reward_scale=10", "classifier.inner_lr=0.1"],
    "VICE": ["baseline=vice", "baseline.reward_placement=refresh"],
    "VICE + count": ["baseline=vice_count", "baseline.reward_placement=refresh"],
    "VICE + RND": ["baseline=vice_rnd"],
    "DDL": ["baseline=ddl", "baseline.reward_placement=refresh"],
    "SAC-sparse": ["baseline=sac_sparse"],
}
STYLES = ["-", "--", ":", "-."]


def main(argv=None) -> list[dict]:
    parser = mr.arg_parser(__doc__, "runs_baselines")
    parser.set_defaults(frames=100_000)
    parser.add_argument(
        "--methods",
        nargs="+",
        default=list(METHODS),
        choices=list(METHODS),
        metavar="METHOD",
        help=f"a subset of {list(METHODS)}",
    )
    parser.add_argument("--zigzag-seeds", type=int, nargs="*", default=[0, 1])
    parser.add_argument("--spiral-seeds", type=int, nargs="*", default=[0])
    args = parser.parse_args(argv)
    runs = args.runs or args.out / "runs_baselines"
    preset, frames = mr.budget(args)
    mazes = {"zigzag_maze": args.zigzag_seeds, "spiral_maze": args.spiral_seeds}
    mazes = {env: seeds for env, seeds in mazes.items() if seeds}
    if not mazes:
        parser.error("--zigzag-seeds and --spiral-seeds are both empty: nothing to run.")

    rows, series = [], {}
    for env, seeds in mazes.items():
        for label in args.methods:
            method = METHODS[label]
            for seed in seeds:
                run_dir = runs / f"{method[0].split('=')[1]}_{env}_seed{seed}"
                overrides = [f"env={env}", *method, *preset, *COMMON, f"seed={seed}", "logger=csv", *args.overrides]
                metrics = mr.run_method(run_dir, overrides, frames)
                series[(env, label, seed)] = metrics
                rows.append(
                    {
                        "method": label,
                        "env": env,
                        "seed": seed,
                        **mr.eval_summary(metrics),
                        # the best epoch's mean end-of-episode distance of the (stochastic) training episodes
                        "closest_train_final_distance": round(min(r["train/final_distance"] for r in metrics), 3),
                    }
                )
    plot_curves(series, list(mazes), args.methods, args.out / "baselines_curves.png")
    return mr.write_rows(rows, args.out / "baselines.csv")


def plot_curves(series: dict, envs: list[str], methods: list[str], path) -> None:
    """Rows: mazes; columns: eval success and eval final distance; colour: method; line style: seed."""
    fig, axes = plt.subplots(len(envs), 2, figsize=(11, 3.6 * len(envs)), squeeze=False)
    colours = {label: f"C{i}" for i, label in enumerate(methods)}
    for (env, label, seed), metrics in series.items():
        row = axes[envs.index(env)]
        for ax, key in zip(row, ("eval/success_rate", "eval/final_distance")):
            ax.plot(
                *mr.curve(metrics, key),
                color=colours[label],
                ls=STYLES[seed % len(STYLES)],
                label=f"{label} seed {seed}",
            )
    for env, row in zip(envs, axes):
        row[0].set_ylabel(f"{env}\neval success rate")
        row[0].set_ylim(-0.05, 1.05)
        row[1].set_ylabel("eval final maze distance")
        row[1].axhline(0.5, color="grey", lw=0.8, ls="--")
        for ax in row:
            ax.set_xlabel("env steps")
        row[1].legend(fontsize=7, ncol=2, loc="upper right")
    fig.suptitle("MURAL and the baselines: same SAC, same env-step budget")
    mr.save_figure(fig, path)


if __name__ == "__main__":
    main()
