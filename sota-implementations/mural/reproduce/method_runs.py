"""Shared by the reproductions that compare methods by training them: run the training script per method and seed,
read its metrics, and draw learning curves and visitation maps over training from its checkpointed replay buffer."""

from __future__ import annotations

import argparse
import csv
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import EngFormatter  # noqa: E402
import torch  # noqa: E402

REPO = Path(__file__).resolve().parents[3]
SCRIPT = REPO / "sota-implementations" / "mural" / "mural.py"


def run_method(run_dir: Path, overrides: list[str], frames: int) -> list[dict]:
    """Train one method into ``run_dir`` (skipped when its metrics already reach ``frames``, resumed when they stop
    short of it) and return its metrics; the run's output tail goes to ``run_dir/train.log``."""
    rows = read_metrics(run_dir)
    if rows and rows[-1]["frames"] >= frames:
        return rows
    args = [
        sys.executable,
        str(SCRIPT),
        *overrides,
        f"collector.total_frames={frames}",
        "num_threads=1",
        f"hydra.run.dir={run_dir}",
        "resume=true" if rows else "resume=false",
    ]
    env = dict(os.environ, MUJOCO_GL="disable")
    out = subprocess.run(args, capture_output=True, text=True, env=env)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "train.log").write_text(out.stdout[-20000:] + out.stderr[-20000:])
    if out.returncode != 0:
        raise RuntimeError(f"training failed ({' '.join(overrides)}):\n{out.stderr[-3000:]}")
    return read_metrics(run_dir)


def read_metrics(run_dir: Path) -> list[dict]:
    from torchrl_mural.training import read_metrics as read  # tolerates a line cut by a kill

    return read(run_dir)


def train_seconds(rows: list[dict]) -> float:
    """The run's wall time: the sum of its per-phase timers (collection, labelling, SAC, classifier, eval...)."""
    return round(sum(v for r in rows for k, v in r.items() if k.startswith("time/") and k != "time/fps"), 1)


def time_to_bar(rows: list[dict], in_a_row: int = 1, bar: float = 0.8) -> tuple[int | None, float | None]:
    """Env steps and seconds of the run's own timers (:func:`train_seconds`) up to the evaluation that completes the
    first ``in_a_row`` consecutive evaluations with success >= ``bar`` (``(None, None)``: never)."""
    streak = 0
    for i, r in enumerate(rows):
        if "eval/success_rate" not in r:
            continue
        streak = streak + 1 if r["eval/success_rate"] >= bar else 0
        if streak == in_a_row:
            return r["frames"], train_seconds(rows[: i + 1])
    return None, None


def curve(rows: list[dict], key: str) -> tuple[list[int], list[float]]:
    pts = [(r["frames"], r[key]) for r in rows if key in r]
    return [p[0] for p in pts], [p[1] for p in pts]


def eval_summary(metrics: list[dict]) -> dict:
    """Frames, best / last eval success and final maze distance, the best epoch's share of successful training
    steps, and the wall time: the columns every method-comparing table starts with."""
    _, success = curve(metrics, "eval/success_rate")
    _, distance = curve(metrics, "eval/final_distance")
    return {
        "frames": metrics[-1]["frames"],
        "best_eval_success": max(success),
        "last_eval_success": success[-1],
        "best_final_distance": round(min(distance), 3),
        "last_final_distance": round(distance[-1], 3),
        "max_train_success": max(r["train/success_rate"] for r in metrics),
        "train_seconds": train_seconds(metrics),
    }


def buffer_positions(run_dir: Path) -> torch.Tensor:
    """True positions ``[n, 2]`` of every stored transition, in collection order (the buffer never wraps here)."""
    from omegaconf import OmegaConf
    from torchrl.data import LazyTensorStorage

    from torchrl_mural.training import latest_checkpoint

    cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    storage = LazyTensorStorage(cfg.replay_buffer.size)  # the storage alone: the buffer's transforms are not needed
    storage.loads(latest_checkpoint(run_dir / "checkpoint") / "replay_buffer" / "storage")
    return storage[: len(storage)]["position"]


VISITATION_FILE = "visitation.pt"  # what a committed run keeps of its replay buffer: a tenth of its true positions


def subsample_indices(n: int, every: int, seed: int = 0) -> torch.Tensor:
    """``n // every`` of the indices ``0..n-1``, drawn uniformly without replacement (seeded), in increasing order.
    Not a stride: the buffer holds each epoch env by env, so ``[::10]`` would keep steps 0, 10, ..., 90 of every
    100-step episode (the start among them) and no other."""
    return torch.randperm(n, generator=torch.Generator().manual_seed(seed))[: n // every].sort().values


def save_visitation(run_dir: Path, dest: Path, every: int = 10) -> Path:
    """Write a ``1 / every`` subsample of the stored true positions of ``run_dir`` (:func:`subsample_indices`,
    float16, in collection order) to ``dest``: enough for visitation pictures and shares over training, ~40 KB per
    100k env steps, where the checkpointed buffer is ~100 MB."""
    positions = buffer_positions(run_dir)
    kept = positions[subsample_indices(len(positions), every)].to(torch.float16)
    dest.mkdir(parents=True, exist_ok=True)
    torch.save({"every": every, "positions": kept}, dest / VISITATION_FILE)
    return dest / VISITATION_FILE


def run_positions(run_dir: Path) -> tuple[torch.Tensor, int]:
    """True positions ``[n, 2]`` (float32) of a run's training states in collection order, and how many stored
    states each stands for: all of them from its checkpoint (1), or :func:`save_visitation`'s subsample in a
    committed copy (its ``every``)."""
    from torchrl_mural.training import latest_checkpoint

    saved = run_dir / VISITATION_FILE
    if saved.exists():
        data = torch.load(saved)
        return data["positions"].to(torch.float32), int(data["every"])
    if not (run_dir / ".hydra" / "config.yaml").exists() or latest_checkpoint(run_dir / "checkpoint") is None:
        raise FileNotFoundError(
            f"{run_dir} has neither {VISITATION_FILE} nor a checkpoint: its training states are gone (collect the "
            "run with exploration.py while its checkpoint is at hand)."
        )
    return buffer_positions(run_dir), 1


def train_each(args, env: str, folders: dict[str, str], runs_name: str) -> list[tuple[str, int, Path]]:
    """``(label, seed, run folder)`` of each method of ``folders`` (label -> baseline and folder name) and seed of
    ``args.seeds`` on ``env``, trained (or found finished) under ``args.runs`` (default ``<out>/<runs_name>``)."""
    runs = args.runs or args.out / runs_name
    preset, frames = budget(args)
    found = []
    for label, method in folders.items():
        for seed in args.seeds:
            run_dir = runs / f"{method}_seed{seed}"
            overrides = [f"env={env}", f"baseline={method}", *preset, f"seed={seed}", "logger=csv"]
            run_method(run_dir, [*overrides, *args.overrides], frames)
            found.append((label, seed, run_dir))
    return found


def committed_runs(root: Path, folders: dict[str, str]) -> list[tuple[str, int, Path]]:
    """``(label, seed, run folder)`` of every committed ``root/<folder>/seed<k>/`` with metrics and at least one
    evaluation, per method label of ``folders`` (label -> method folder), in that order and by seed."""
    found = []
    for label, folder in folders.items():
        for metrics in (root / folder).glob("seed*/metrics.jsonl"):
            seed = re.fullmatch(r"seed(\d+)", metrics.parent.name)
            if seed and any("eval/success_rate" in r for r in read_metrics(metrics.parent)):
                found.append((label, int(seed[1]), metrics.parent))
    found.sort(key=lambda run: (list(folders).index(run[0]), run[1]))
    if not found:
        raise FileNotFoundError(
            f"no committed runs with an evaluation under {root} (expected {', '.join(folders.values())}/seed<k>/)"
        )
    return found


def arg_parser(doc: str, runs_name: str) -> argparse.ArgumentParser:
    """The options every method-comparing reproduction takes; scripts add their own (seeds, env, ...)."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="smoke-sized runs (a test, not the figure)")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "results" / "reproduce")
    parser.add_argument("--runs", type=Path, default=None, help=f"run folders (default: <out>/{runs_name})")
    parser.add_argument("--frames", type=int, default=50_000)
    parser.add_argument("--overrides", nargs="*", default=[], help="extra Hydra overrides for every run")
    return parser


def budget(args) -> tuple[list[str], int]:
    """The preset override and the frames of a run: smoke-sized in ``--fast`` mode."""
    return (["preset=smoke"], 600) if args.fast else (["preset=cpu"], args.frames)


def plot_two_panels(
    series: dict[str, list[dict]],
    keys: tuple[str, str],
    ylabels: tuple[str, str],
    title: str,
    path: Path,
    hlines: tuple[float | None, float | None] = (None, None),
) -> Path:
    """Two metrics over env steps, one line per run; optional dashed reference lines per panel."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for label, rows in series.items():
        for ax, key in zip(axes, keys):
            ax.plot(*curve(rows, key), label=label)
    for ax, ylabel, hline in zip(axes, ylabels, hlines):
        ax.set_xlabel("env steps")
        ax.set_ylabel(ylabel)
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))  # 250k, not 250000 (the ticks ran together)
        if hline is not None:
            ax.axhline(hline, color="grey", lw=0.8, ls="--")
    # Right of the second panel (the old legend, below the first, made tight_layout widen the gap between panels).
    axes[1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    fig.suptitle(title)
    return save_figure(fig, path)


def save_figure(fig, path: Path, dpi: int = 100) -> Path:
    """Lay out, write (making the folder) and close a figure."""
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def write_rows(rows: list[dict], path: Path) -> list[dict]:
    """The result rows as CSV (and printed)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    for r in rows:
        print(r)
    print(f"written to {path.parent} at {time.strftime('%Y-%m-%d %H:%M:%S')}")
    return rows


def plot_visitation_over_training(
    positions: dict[str, torch.Tensor],
    layout,
    path: Path,
    *,
    slices: int = 3,
    goal_examples: torch.Tensor | None = None,
    extra=None,
    frames: dict[str, int] | None = None,
) -> Path:
    """One row per method, one column per consecutive ``1/slices`` of its training states: log visit counts. The
    titles give env steps: ``frames[label]`` for all of a method's states (a subsample's), else one per state."""
    from torchrl_mural.plotting import draw_maze, visitation_histogram

    fig, axes = plt.subplots(len(positions), slices, figsize=(3.2 * slices, 3.0 * len(positions)), squeeze=False)
    for row, (label, pos) in enumerate(positions.items()):
        n = pos.shape[0]
        steps = (frames or {}).get(label, n)
        for col in range(slices):
            part = pos[col * n // slices : (col + 1) * n // slices]
            ax = axes[row][col]
            draw_maze(
                layout,
                ax=ax,
                heatmap=torch.log1p(visitation_histogram(part, layout, 40)),
                goal_examples=goal_examples,
                title=f"{label}: steps {col * steps / slices / 1000:.3g}k-{(col + 1) * steps / slices / 1000:.3g}k",
            )
            if extra is not None:
                extra(ax)
    return save_figure(fig, path, dpi=80)
