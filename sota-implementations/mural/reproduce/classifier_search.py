"""Which meta-NML settings keep CNML's ordering through an online run (issue 18): a search on a replayable schedule.

    python sota-implementations/mural/reproduce/classifier_search.py                 # every candidate, ~3.5 min each
    python sota-implementations/mural/reproduce/classifier_search.py --worker 0/2 &  # two processes share the list
    python sota-implementations/mural/reproduce/classifier_search.py --worker 1/2
    python sota-implementations/mural/reproduce/classifier_search.py --fast --out /tmp/search

A MURAL run's classifier is warm-started every epoch on a growing replay. Training SAC for each candidate costs
hours here, so this replays the classifier's side of a run on the zigzag maze without the policy: the visited region
grows along the maze (at epoch t, every free state whose maze distance from the goal exceeds D_start - r_t, with
r_t going from 2 to D_start - 2 over ``--epochs``), 1000 new states per epoch, and each epoch the classifier is
fit as :class:`~torchrl_mural.training.ClassifierTrainer` does (160 updates at the first fit, 16 after, on
``negatives_per_fit`` states drawn from everything stored). Every 10 epochs
:func:`~torchrl_mural.training.fidelity.cnml_fidelity` scores it against exact tabular CNML (50x50 grid).

Every candidate starts from the classifier group's config (``conf/classifier/meta_nml.yaml``, (512, 512)) and
changes what its row says. Writes under ``--out`` (default ``docs/results/cnml_fidelity``):
``classifier_search.csv`` (candidate x checkpoint), ``classifier_search_summary.csv`` (per candidate: the lowest
p(goal) over the run, the highest p(visited), the mean frontier p and Spearman, seconds per epoch) and
``classifier_search.png``.
"""

from __future__ import annotations

import method_runs as mr  # first: it selects matplotlib's Agg backend
import matplotlib.pyplot as plt

import argparse
import csv
import time
from pathlib import Path

import torch

from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.training.fidelity import cnml_fidelity
from torchrl_mural.builders import make_classifier, resolve_config

REPO = mr.REPO

AUTHORS = [
    "inner_lr=0.01",
    "queries_from=negatives",
    "encoding=none",
    "num_pool_negatives=1024",
    "negatives_per_fit=1024",
]
CANDIDATES = {
    "authors_maze_values": AUTHORS,
    "inner0.1": [
        "inner_lr=0.1",
        "queries_from=negatives",
        "encoding=none",
        "num_pool_negatives=1024",
        "negatives_per_fit=1024",
    ],
    # the MetaNML constructor's defaults (but (512, 512) wide): what a library user gets
    "inner0.1_both (constructor)": [
        "inner_lr=0.1",
        "queries_from=both",
        "encoding=none",
        "num_pool_negatives=1024",
        "negatives_per_fit=1024",
    ],
    "inner0.1_fourier": [
        "inner_lr=0.1",
        "queries_from=negatives",
        "encoding=fourier",
        "num_pool_negatives=1024",
        "negatives_per_fit=1024",
    ],
    "inner0.1_both_fourier": [
        "inner_lr=0.1",
        "queries_from=both",
        "encoding=fourier",
        "num_pool_negatives=1024",
        "negatives_per_fit=1024",
    ],
    "inner0.01_both_fourier": [
        "inner_lr=0.01",
        "queries_from=both",
        "encoding=fourier",
        "num_pool_negatives=1024",
        "negatives_per_fit=1024",
    ],
    "inner0.1_both_pool4k": ["inner_lr=0.1", "queries_from=both", "encoding=none"],
    "inner0.1_both_fourier_pool4k (ours)": [],
    # a narrower kernel: less of the visits' "visited" spreads across a wall (0.1 weight at 0.25 instead of 0.5)
    "inner0.1_both_fourier_pool4k_lambda0.25": ["lambda_dist=0.25"],
    "inner0.1_both_fourier_lambda0.25": ["lambda_dist=0.25", "num_pool_negatives=1024", "negatives_per_fit=1024"],
    # the narrow kernel needs a denser pool (each visited query must still find visited neighbours in it)
    "inner0.1_both_fourier_pool8k_lambda0.25": [
        "lambda_dist=0.25",
        "num_pool_negatives=8192",
        "negatives_per_fit=8192",
    ],
}


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="tiny networks and 4 epochs (a test, not the result)")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "results" / "cnml_fidelity")
    parser.add_argument("--candidates", nargs="*", default=None, help=f"subset of {list(CANDIDATES)}")
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--worker", default="0/1", help="i/n: run every n-th candidate from the i-th")
    parser.add_argument("--report-only", action="store_true", help="tabulate the rows already written")
    parser.add_argument("--seed", type=int, default=0)
    return parser.parse_args(argv)


def classifier_config(changes: list[str], fast: bool):
    """The composed config: the classifier group's values with the candidate's ``changes`` on top."""
    from hydra import compose, initialize_config_dir

    if fast:  # smoke-sized networks and pools; the candidate's other changes still apply
        changes = [c for c in changes if not c.startswith(("num_pool_negatives", "negatives_per_fit"))]
    extra = ["preset=smoke"] if fast else []
    overrides = [*extra, *(f"classifier.{c}" for c in changes)]
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return resolve_config(compose("config", overrides=overrides))


def run_candidate(name: str, args) -> list[dict]:
    torch.manual_seed(args.seed)
    g = torch.Generator().manual_seed(args.seed)
    env = PointMazeEnv("zigzag")
    cfg = classifier_config(CANDIDATES[name], args.fast)
    model = make_classifier(cfg, env)
    xy = torch.rand(200_000, 2, generator=g) * 8 - 4
    xy = xy[~env.is_in_wall(xy)]
    d = env.maze_distance(xy)
    d_start = float(env.maze_distance(torch.tensor([env.layout.start])))
    goal = env.goal_examples(150, generator=g)
    stored, rows = [], []
    epochs = 4 if args.fast else args.epochs
    fit_seconds = 0.0
    for epoch in range(epochs + 1):
        reach = 2.0 + (d_start - 4.0) * epoch / epochs
        region = xy[d > d_start - reach]
        stored.append(region[torch.randint(len(region), (1000,), generator=g)])
        visited = torch.cat(stored)
        negatives = visited[torch.randint(len(visited), (int(cfg.classifier.negatives_per_fit),), generator=g)]
        t0 = time.perf_counter()
        steps = cfg.classifier.initial_fit_steps if epoch == 0 else cfg.classifier.fit_steps
        model.fit(goal, negatives, num_steps=int(steps))
        if epoch > 0:
            fit_seconds += time.perf_counter() - t0
        if epoch % (2 if args.fast else 10) == 0:
            report = cnml_fidelity(
                model, goal, visited, low=-4.0, high=4.0, bins=50, free=lambda p: ~env.is_in_wall(p), generator=g
            )
            rows.append(
                {
                    "candidate": name,
                    "epoch": epoch,
                    "states": len(visited),
                    "reach": round(reach, 2),
                    **{k: round(v, 4) if isinstance(v, float) else v for k, v in report.row().items()},
                    "fit_seconds_per_epoch": round(fit_seconds / max(epoch, 1), 2),
                }
            )
            print(rows[-1], flush=True)
    return rows


def summarise(rows: list[dict]) -> list[dict]:
    out = []
    for name in dict.fromkeys(r["candidate"] for r in rows):
        mine = [r for r in rows if r["candidate"] == name]
        late = [r for r in mine if r["epoch"] > 0]
        out.append(
            {
                "candidate": name,
                "changes": " ".join(CANDIDATES.get(name, [])) or "(the classifier group's values)",
                "min_p_goal": min(r["p_goal"] for r in mine),
                "max_p_visited": max(r["p_visited"] for r in mine),
                "mean_p_frontier": round(sum(r["p_frontier"] for r in late) / max(len(late), 1), 3),
                "mean_spearman": round(sum(r["spearman"] for r in late) / max(len(late), 1), 3),
                "fit_seconds_per_epoch": mine[-1]["fit_seconds_per_epoch"],
            }
        )
    return out


def plot(rows: list[dict], path) -> None:
    fig, axes = plt.subplots(1, 4, figsize=(18, 3.8))
    for name in dict.fromkeys(r["candidate"] for r in rows):
        mine = [r for r in rows if r["candidate"] == name]
        for ax, key in zip(axes, ("p_goal", "p_frontier", "p_visited", "spearman")):
            ax.plot([r["states"] for r in mine], [r[key] for r in mine], marker="o", ms=3, label=name)
            ax.set_title(key)
            ax.set_xlabel("stored states")
    axes[0].legend(fontsize=7)
    mr.save_figure(fig, path)


def main(argv=None) -> list[dict]:
    args = parse_args(argv)
    torch.set_flush_denormal(True)
    torch.set_num_threads(1)
    csv_path = args.out / "classifier_search.csv"
    names = args.candidates or list(CANDIDATES)
    if args.fast and args.candidates is None:
        names = ["authors_maze_values", "inner0.1_both_fourier_pool4k (ours)"]
    index, count = (int(v) for v in args.worker.split("/"))
    rows = []
    if not args.report_only:
        for name in names[index::count]:
            rows += run_candidate(name, args)
            part = args.out / "classifier_search_parts" / f"{name.split(' ')[0]}.csv"
            mr.write_rows([r for r in rows if r["candidate"] == name], part)
    parts = sorted((args.out / "classifier_search_parts").glob("*.csv"))
    rows = [
        {k: (float(v) if k not in ("candidate",) else v) for k, v in r.items()}
        for p in parts
        for r in csv.DictReader(open(p))
    ]
    rows = [r for n in CANDIDATES for r in rows if r["candidate"] == n]
    if not rows:
        raise SystemExit(f"no rows under {args.out / 'classifier_search_parts'}")
    mr.write_rows(rows, csv_path)
    plot(rows, args.out / "classifier_search.png")
    return mr.write_rows(summarise(rows), args.out / "classifier_search_summary.csv")


if __name__ == "__main__":
    main()
