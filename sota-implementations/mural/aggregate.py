"""Aggregate runs into a table and a learning-curve plot.

    python sota-implementations/mural/aggregate.py multirun/<sweep folder>        # every job of a multirun
    python sota-implementations/mural/aggregate.py runs/mural/zigzag_maze/*       # any set of run folders

A run folder is any folder holding ``metrics.jsonl`` (written by mural.py). Writes ``summary.md`` and
``learning_curves.png`` into the first argument's folder (or ``--out``) and prints the table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from torchrl_mural.training import read_metrics  # noqa: E402


def find_runs(paths: list[Path]) -> list[Path]:
    runs = []
    for path in paths:
        if (path / "metrics.jsonl").exists():
            runs.append(path)
        else:
            runs.extend(sorted(p.parent for p in path.glob("**/metrics.jsonl")))
    return sorted(set(runs))


def run_label(run: Path) -> str:
    overrides = run / ".hydra" / "overrides.yaml"
    if overrides.exists():
        lines = [ln.strip("- \n") for ln in overrides.read_text().splitlines() if ln.strip().startswith("-")]
        if lines:
            return " ".join(lines)
    return run.name


def summarize(run: Path, last_k: int, label: str = "overrides") -> dict:
    rows = read_metrics(run)
    evals = [r for r in rows if "eval/success_rate" in r]
    wall = sum(v for r in rows for k, v in r.items() if k.startswith("time/") and k != "time/fps")
    tail = evals[-last_k:]
    return {
        "run": run.name if label == "folder" else run_label(run),
        "frames": rows[-1]["frames"] if rows else 0,
        "evals": len(evals),
        "final_success": sum(r["eval/success_rate"] for r in tail) / len(tail) if tail else float("nan"),
        "best_success": max((r["eval/success_rate"] for r in evals), default=float("nan")),
        "final_distance": sum(r["eval/final_distance"] for r in tail) / len(tail)
        if tail and "eval/final_distance" in tail[0]
        else float("nan"),
        "wall_s": wall,
        "curve": [(r["frames"], r["eval/success_rate"], r.get("eval/final_distance", float("nan"))) for r in evals],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description="Aggregate MURAL runs")
    parser.add_argument("paths", nargs="+", type=Path)
    parser.add_argument("--last-k", type=int, default=5, help="evaluations averaged for the final success rate")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument(
        "--label",
        choices=["overrides", "folder"],
        default="overrides",
        help="name runs by their command-line overrides or by their folder names",
    )
    args = parser.parse_args()
    runs = find_runs(args.paths)
    if not runs:
        raise SystemExit(f"No metrics.jsonl under {[str(p) for p in args.paths]}.")
    out = args.out or (args.paths[0] if args.paths[0].is_dir() else args.paths[0].parent)
    out.mkdir(parents=True, exist_ok=True)
    summaries = [summarize(r, args.last_k, args.label) for r in runs]
    lines = [
        f"| run | frames | evals | success (last {args.last_k} evals) | best success | final distance to the goal "
        "| wall time (s) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for s in summaries:
        lines.append(
            f"| {s['run']} | {s['frames']} | {s['evals']} | {s['final_success']:.2f} | {s['best_success']:.2f} | "
            f"{s['final_distance']:.2f} | {s['wall_s']:.0f} |"
        )
    table = "\n".join(lines)
    print(table)
    (out / "summary.md").write_text(table + "\n")
    fig, (ax, ax_dist) = plt.subplots(1, 2, figsize=(12, 4))
    for s in summaries:
        if s["curve"]:
            frames, success, distance = zip(*s["curve"])
            ax.plot(frames, success, marker=".", label=s["run"])
            ax_dist.plot(frames, distance, marker=".", label=s["run"])
    ax.set_xlabel("env steps")
    ax.set_ylabel("eval success rate")
    ax.set_ylim(-0.05, 1.05)
    ax_dist.set_xlabel("env steps")
    ax_dist.set_ylabel("eval final distance to goal")
    # The legend below both panels: long run names must not squeeze the plots.
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(3, max(1, len(labels))), fontsize=7)
    fig.subplots_adjust(bottom=0.12 + 0.05 * ((len(labels) + 2) // 3))
    fig.savefig(out / "learning_curves.png", dpi=110, bbox_inches="tight")
    print(f"wrote {out / 'summary.md'} and {out / 'learning_curves.png'}")


if __name__ == "__main__":
    main()
