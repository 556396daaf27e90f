"""The headline runs (issue 19): MURAL, VICE and SAC-sparse on the zigzag and spiral mazes, collected and tabulated.

The runs themselves are long (up to the paper's 1M env steps) and outlive a working session, so they live outside
the work tree, e.g. ``$HOME/mural-runs/headline/<env>/<method>/seed<k>/``, and continue with ``resume=true``:

    python sota-implementations/mural/mural.py preset=cpu env=zigzag_maze baseline=mural seed=0 num_threads=1 \\
        collector.total_frames=1000000 hydra.run.dir=$HOME/mural-runs/headline/zigzag_maze/mural/seed0 [resume=true]

A variant of a method (the same ``baseline=`` with other settings) gets its own folder name, e.g. ``mural_region``
(MURAL with ``env.goal_example_radius=0.5``); its ``.hydra/overrides.yaml`` says what differs.

This script copies what the results keep of each run (``metrics.jsonl``, ``.hydra/``, the picture of its last
evaluation) to ``docs/results/headline/<env>/<method>/seed<k>/`` and writes the table (``headline.csv``: success
as the mean of the last 3 evaluations, first success, best distance, wall time) and the learning curves
(``headline_curves.png``):

    python sota-implementations/mural/reproduce/headline.py --runs $HOME/mural-runs/headline
    python sota-implementations/mural/reproduce/headline.py --report-only      # from the copies alone
"""
from __future__ import annotations

import argparse
import platform
import shutil
from pathlib import Path

import method_runs as mr

OUT = mr.REPO / "docs" / "results" / "headline"
METHODS = ("mural", "vice", "sac_sparse")


def collect(runs: Path, out: Path) -> list[Path]:
    """Copy ``metrics.jsonl``, ``.hydra/`` and the last picture of every ``<env>/<method>/seed<k>`` under ``runs``."""
    copied = []
    for metrics in sorted(runs.glob("*/*/seed*/metrics.jsonl")):
        run = metrics.parent
        dest = out / run.relative_to(runs)
        dest.mkdir(parents=True, exist_ok=True)
        shutil.copy2(metrics, dest / "metrics.jsonl")
        if (run / ".hydra").is_dir():
            shutil.copytree(run / ".hydra", dest / ".hydra", dirs_exist_ok=True)
        pictures = sorted((run / "pictures").glob("epoch_*.png"))
        for old in dest.glob("epoch_*.png"):  # keep only the newest picture
            old.unlink()
        if pictures:
            shutil.copy2(pictures[-1], dest / pictures[-1].name)
        copied.append(dest)
    return copied


def first_success(rows: list[dict]) -> int | None:
    """Env steps at the first evaluation with success (None: never)."""
    return next((r["frames"] for r in rows if r.get("eval/success_rate", 0) > 0), None)


def last_success(rows: list[dict], k: int = 3) -> float:
    """Mean eval success over the last ``k`` evaluations (the issue's success measure)."""
    _, success = mr.curve(rows, "eval/success_rate")
    return round(sum(success[-k:]) / len(success[-k:]), 3) if success else float("nan")


def table(out: Path) -> list[dict]:
    rows = []
    for metrics in sorted(out.glob("*/*/seed*/metrics.jsonl")):
        run = metrics.parent
        data = mr.read_metrics(run)
        if not any("eval/success_rate" in r for r in data):
            continue
        env, method = run.parent.parent.name, run.parent.name
        summary = mr.eval_summary(data)
        rows.append({
            "env": env, "method": method, "seed": run.name.removeprefix("seed"),
            "frames": summary["frames"],
            "success_last3": last_success(data),
            "first_success_frames": first_success(data),
            "best_final_distance": summary["best_final_distance"],
            "last_final_distance": summary["last_final_distance"],
            "train_hours": round(summary["train_seconds"] / 3600, 2),
            "hardware": f"{platform.machine()} CPU, 1 thread per run (two runs share 2 vCPUs)",
        })
    return rows


def plot(out: Path) -> Path | None:
    import matplotlib.pyplot as plt

    runs = sorted(out.glob("*/*/seed*/metrics.jsonl"))
    envs = sorted({p.parent.parent.parent.name for p in runs})
    if not envs:
        return None
    fig, axes = plt.subplots(2, len(envs), figsize=(5.5 * len(envs), 6.5), squeeze=False)
    colors = {"mural": "tab:green", "vice": "tab:orange", "sac_sparse": "tab:grey"}
    variant_colors = iter(["tab:purple", "tab:olive", "tab:cyan", "tab:brown"])  # e.g. mural_region
    for col, env in enumerate(envs):
        for metrics in runs:
            run = metrics.parent
            if run.parent.parent.name != env:
                continue
            method, data = run.parent.name, mr.read_metrics(run)
            if method not in colors:
                colors[method] = next(variant_colors, None)
            label, style = f"{method} {run.name}", ("-", "--", ":", "-.")[int(run.name.removeprefix("seed")) % 4]
            for row, key in enumerate(("eval/success_rate", "eval/final_distance")):
                axes[row][col].plot(*mr.curve(data, key), label=label, color=colors.get(method), ls=style, alpha=0.8)
        axes[0][col].set_title(env)
        axes[0][col].set_ylabel("eval success")
        axes[1][col].set_ylabel("eval final maze distance")
        axes[1][col].set_xlabel("env steps")
        axes[0][col].legend(fontsize=7)
    return mr.save_figure(fig, out / "headline_curves.png")


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=Path.home() / "mural-runs" / "headline")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--report-only", action="store_true", help="tabulate the copies in --out only")
    args = parser.parse_args(argv)
    if not args.report_only:
        collect(args.runs, args.out)
    rows = table(args.out)
    if rows:
        mr.write_rows(rows, args.out / "headline.csv")
        plot(args.out)
    return rows


if __name__ == "__main__":
    main()
