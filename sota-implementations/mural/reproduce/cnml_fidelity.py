"""CNML fidelity of meta-NML on real replay data (issue 18): the run's own classifier vs a fresh fit vs exact CNML.

    python sota-implementations/mural/reproduce/cnml_fidelity.py --train            # 150k-step cpu-preset MURAL run(s)
    python sota-implementations/mural/reproduce/cnml_fidelity.py --runs ~/mural-runs/fidelity/seed0
    python sota-implementations/mural/reproduce/cnml_fidelity.py --fast --out /tmp/fidelity

A snapshot is a checkpoint kept by ``checkpoint.snapshot_epochs`` (default here: epochs 10, 50 and 150, i.e. about
10k, 50k and 150k stored states): the run's replay buffer, success examples and classifier state. For each snapshot,
:func:`torchrl_mural.training.fidelity.cnml_fidelity` scores

* ``online``: the run's own classifier at that moment (warm-started every epoch, as MURAL trains it),
* ``fresh``: a classifier of the same config fit from scratch on the same data (``initial_fit_steps`` updates on
  ``negatives_per_fit`` visited states), seeded by ``--seed``, and
* ``tabular``: exact CNML itself on the same grid and data, the reference row: what a perfectly faithful classifier
  scores on the issue's bars (e.g. p(goal) = (G+1)/(N+G+2) falls once the agent's visits reach the goal cells),

against exact tabular CNML, (G+1)/(N+G+2), on the cells of the pictures' grid (``eval.picture_resolution``): mean p
on the goal examples, on the unvisited frontier cells, on all unvisited cells and on visited states, and Spearman's
rank correlation with the tabular p over the free cells. The gap between ``online`` and ``fresh`` is what the online
schedule costs; the gap to ``tabular`` is what the function approximation costs. Each row's ``fails`` names the
issue's bars it misses (:class:`~torchrl_mural.training.fidelity.FidelityBars`). Writes ``cnml_fidelity.csv`` and
one picture per snapshot (online p, fresh p, tabular p, online - tabular) under ``--out`` (default
``docs/results/cnml_fidelity``).
"""

from __future__ import annotations

import method_runs as mr  # first: it selects matplotlib's Agg backend
import matplotlib.pyplot as plt

import argparse
import csv
import time
from pathlib import Path

import torch
import yaml
from omegaconf import OmegaConf
from torchrl.data import LazyTensorStorage

from torchrl_mural.plotting import draw_maze
from torchrl_mural.training import load_checkpoint
from torchrl_mural.data import capped_cell_indices, gather_features
from torchrl_mural.training.fidelity import FidelityBars, cnml_fidelity
from torchrl_mural.builders import make_classifier, make_env

SNAPSHOTS = (10, 50, 150)
FRAMES = 150_000
FAST_SNAPSHOTS = (2, 4)


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, nargs="*", default=None, help="run folders to measure")
    parser.add_argument("--train", action="store_true", help="train the runs first (resumed if they exist)")
    parser.add_argument("--seeds", type=int, nargs="*", default=[0])
    parser.add_argument("--epochs", type=int, nargs="*", default=None, help="snapshot epochs (default 10 50 150)")
    parser.add_argument("--overrides", nargs="*", default=[], help="extra Hydra overrides of the trained runs")
    parser.add_argument("--fast", action="store_true", help="a smoke-sized run and measure (a test, not the result)")
    parser.add_argument("--out", type=Path, default=mr.REPO / "docs" / "results" / "cnml_fidelity")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fresh fits and the visited-state draws")
    parser.add_argument(
        "--fresh-variants",
        nargs="*",
        default=[],
        metavar="KEY=VALUE[,KEY=VALUE]",
        help="more fresh fits, each with these classifier values changed (e.g. lambda_dist=0.25)",
    )
    return parser.parse_args(argv)


def train(run_dir: Path, seed: int, epochs: tuple[int, ...], args) -> None:
    preset, frames = (["preset=smoke"], 800) if args.fast else (["preset=cpu"], FRAMES)
    overrides = [
        *preset,
        "env=zigzag_maze",
        "baseline=mural",
        f"seed={seed}",
        f"checkpoint.snapshot_epochs=[{','.join(map(str, epochs))}]",
        *args.overrides,
    ]
    if not args.fast:
        overrides.append("checkpoint.every_epochs=10")
    mr.run_method(run_dir, overrides, frames)


def load_snapshot(run_dir: Path, epoch: int) -> tuple[dict, object, torch.Tensor]:
    """The checkpoint of ``epoch``, its config and the classifier inputs of every stored transition."""
    state = load_checkpoint(run_dir / "checkpoint", step=epoch)
    cfg = OmegaConf.create(state["config"])
    storage = LazyTensorStorage(cfg.replay_buffer.size)  # the storage alone: the buffer's transforms are not needed
    storage.loads(run_dir / "checkpoint" / f"ckpt_{epoch:09d}" / "replay_buffer" / "storage")
    stored = storage[: len(storage)]
    return state, cfg, gather_features(stored, list(cfg.env.classifier_keys), dtype=torch.float32)


def grid_of(cfg, env) -> dict:
    """The grid arguments of :func:`cnml_fidelity` for a run's maze: state box, walls, the pictures' resolution."""
    box = env.observation_spec[cfg.env.classifier_keys[0]].space
    return {
        "low": box.low.reshape(-1)[:2],
        "high": box.high.reshape(-1)[:2],
        "free": lambda xy: ~env.is_in_wall(xy),
        "bins": int(cfg.eval.picture_resolution),
    }


def fresh_classifier(cfg, env, goal, visited, variant: str = "", *, seed: int = 0):
    """A new classifier of ``cfg.classifier`` changed by ``variant`` (``"key=value,..."`` under ``classifier.``),
    fit once for ``initial_fit_steps`` on ``goal`` against negatives drawn from ``visited`` as the trainer draws
    them (:meth:`ClassifierTrainer.sample_negatives`); returns it and the fit's seconds."""
    variant_cfg = cfg.copy()
    for change in filter(None, variant.split(",")):
        key, sep, value = change.partition("=")
        if not sep:
            raise ValueError(f"a fresh variant is key=value,..., got {change!r} in {variant!r}.")
        OmegaConf.update(variant_cfg, f"classifier.{key}", yaml.safe_load(value))
    torch.manual_seed(seed)
    model = make_classifier(variant_cfg, env)
    t0 = time.perf_counter()
    n, cell = int(variant_cfg.classifier.negatives_per_fit), variant_cfg.classifier.get("negatives_cell_size")
    cap = float(variant_cfg.classifier.get("negatives_cap_quantile", 0.5))
    index = torch.randint(len(visited), (n,)) if cell is None else capped_cell_indices(visited, n, cell, cap)
    model.fit(goal, visited[index], num_steps=int(variant_cfg.classifier.initial_fit_steps))
    return model, time.perf_counter() - t0


def measure(run_dir: Path, epoch: int, args) -> tuple[list[dict], dict, dict]:
    state, cfg, visited = load_snapshot(run_dir, epoch)
    env = make_env(cfg, batch_size=1, seed=0)
    goal = state["success_examples"]
    grid = grid_of(cfg, env)

    online = make_classifier(cfg, env)
    online.load_state_dict(state["classifier"])
    models, fit_seconds = {"online": online}, {}
    for variant in ["", *args.fresh_variants]:
        name = f"fresh[{variant}]" if variant else "fresh"
        models[name], fit_seconds[name] = fresh_classifier(cfg, env, goal, visited, variant, seed=args.seed)

    rows, reports = [], {}
    scored = list(models.items())  # the online report's exact-CNML model joins the end as the reference row
    for name, model in scored:
        generator = torch.Generator().manual_seed(args.seed)
        torch.manual_seed(args.seed)
        report = cnml_fidelity(model, goal, visited, generator=generator, **grid)
        reports[name] = report
        rows.append(
            {
                "run": run_dir.name,
                "epoch": epoch,
                "states": len(visited),
                "classifier": name,
                **{k: round(v, 4) if isinstance(v, float) else v for k, v in report.row().items()},
                "fit_seconds": round(fit_seconds[name], 1) if name in fit_seconds else None,
                "fails": " ".join(FidelityBars().failed(report)) or "none",
            }
        )
        if name == "online":  # exact CNML on the scores' own grid and data (frontier and unvisited 1/2, Theorem 1)
            scored.append(("tabular", report.tabular))
    return rows, reports, state


def picture(reports: dict, layout, goal: torch.Tensor, title: str, path: Path) -> Path:
    """The run's p, every fresh fit's p (``--fresh-variants`` included), tabular CNML's p and the run's difference."""
    online = reports["online"]
    panels = [(online.grid_p, "p, the run's classifier", (0, 1), "viridis")]
    panels += [
        (report.grid_p, f"p, {name.replace('fresh', 'fresh fit', 1)}", (0, 1), "viridis")
        for name, report in reports.items()
        if name not in ("online", "tabular")
    ]
    panels += [
        (online.grid_tabular, "p, tabular CNML", (0, 1), "viridis"),
        (online.grid_p - online.grid_tabular, "run's p - tabular p", (-1, 1), "coolwarm"),
    ]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.75 * len(panels), 4.6))
    for ax, (grid, label, limits, cmap) in zip(axes, panels):
        head, _, variant = label.partition("[")  # long variant names wrap: one override per line
        panel_title = head + ("\n[" + variant.replace(",", ",\n") if variant else "")
        draw_maze(
            layout,
            ax=ax,
            heatmap=grid.T,
            heatmap_label=head,
            heatmap_range=limits,
            cmap=cmap,
            goal_examples=goal,
            title=panel_title,
        )
    fig.suptitle(title)
    return mr.save_figure(fig, path)


def main(argv=None) -> list[dict]:
    args = parse_args(argv)
    torch.set_flush_denormal(True)
    torch.set_num_threads(1)
    epochs = tuple(args.epochs or (FAST_SNAPSHOTS if args.fast else SNAPSHOTS))
    runs = args.runs or [args.out / "runs" / f"seed{s}" for s in args.seeds]
    if args.train or args.fast:
        if len(runs) != len(args.seeds):
            raise SystemExit(f"--train needs one seed per run folder, got {len(runs)} runs and seeds {args.seeds}.")
        for run_dir, seed in zip(runs, args.seeds):
            train(run_dir, seed, epochs, args)
    rows = []
    for run_dir in runs:
        for epoch in epochs:
            if not (run_dir / "checkpoint" / f"ckpt_{epoch:09d}").exists():
                print(f"{run_dir}: no snapshot of epoch {epoch} yet, skipped")
                continue
            new_rows, reports, state = measure(run_dir, epoch, args)
            rows += new_rows
            layout = OmegaConf.create(state["config"]).env.layout
            picture(
                reports,
                layout,
                state["goal_positions"],
                f"{run_dir.name}, epoch {epoch} ({new_rows[0]['states']} states)",
                args.out / f"fidelity_{run_dir.name}_epoch{epoch:03d}.png",
            )
    if not rows:
        raise SystemExit("no snapshot to measure: train first (--train) or name run folders with --runs.")
    for run_dir in runs:  # one part per snapshot, so that later snapshots add rows to the table
        for epoch in epochs:
            part = [r for r in rows if r["run"] == run_dir.name and r["epoch"] == epoch]
            if part:
                mr.write_rows(part, args.out / "cnml_fidelity_parts" / f"{run_dir.name}_epoch{epoch:03d}.csv")
    # The runs' own per-epoch diagnostics: p on goal examples (the acceptance: >= 0.9 at every epoch) and the eval
    # policy's final maze distance.
    series = {run_dir.name: mr.read_metrics(run_dir) for run_dir in runs}
    mr.plot_two_panels(
        series,
        ("classifier/p_success_goal", "eval/final_distance"),
        ("classifier p(success) on goal examples", "eval final maze distance"),
        "MURAL runs: the online classifier on the goal examples, and the eval policy",
        args.out / "classifier_over_runs.png",
        hlines=(0.9, 0.5),
    )
    table = [r for p in sorted((args.out / "cnml_fidelity_parts").glob("*.csv")) for r in csv.DictReader(open(p))]
    mr.write_rows(table, args.out / "cnml_fidelity.csv")
    return rows


if __name__ == "__main__":
    main()
