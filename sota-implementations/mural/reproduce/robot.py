"""The paper's robot tasks (issue 37): the oracle gate, then MURAL, VICE and SAC-sparse, collected and tabulated.

Runs live outside the work tree as ``$HOME/mural-runs/robot/<task>/<method>/seed<k>/`` (``oracle`` for the gate, a
named folder for a variant, as on the mazes) and continue with ``resume=true``:

    python sota-implementations/mural/mural.py env=sawyer_push baseline=oracle seed=0 collector.total_frames=150000 \\
        hydra.run.dir=$HOME/mural-runs/robot/sawyer_push/oracle/seed0
    python sota-implementations/mural/reproduce/robot.py --runs $HOME/mural-runs/robot   # copy, table, curves
    python sota-implementations/mural/reproduce/robot.py --report-only                  # from the copies alone
    python sota-implementations/mural/reproduce/robot.py --check-rows 2 --only "sawyer_door/*/seed0"

It copies ``metrics.jsonl`` and ``.hydra/`` of every run to ``docs/results/robot/<task>/<method>/seed<k>/`` (as
``headline.py`` does) and draws each run's own curves there (``curves.png``: the robot tasks have no state-space
picture), then writes ``robot.csv`` (one row per run: env steps, last-3 eval success, first success, env steps and
minutes of the run's own timers to the first evaluation at the 80 % bar and to three in a row, closest and last
eval goal distance) and ``robot_curves.png`` (eval success and goal distance against env steps, one column per task,
every method and seed). ``--check-rows K`` re-runs the first K epochs of each copy (``--only``: those whose
``<task>/<method>/seed<k>`` matches a glob) from its own overrides and compares the rows (``headline.check_rows``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import headline
import method_runs as mr

OUT = mr.REPO / "docs" / "results" / "robot"
TASKS = ("sawyer_push", "sawyer_door", "sawyer_pick", "ant_maze", "hand_relocate")
COLORS = {"oracle": "tab:grey", "mural": "tab:blue", "vice": "tab:orange", "sac_sparse": "tab:brown"}
PANELS = (("eval/success_rate", "eval success"), ("eval/final_distance", "eval final goal distance"))


def plot_run(run: Path) -> Path | None:
    """``curves.png`` in ``run``: its eval success and final goal distance against env steps."""
    import matplotlib.pyplot as plt

    data = mr.read_metrics(run)
    if not any("eval/success_rate" in r for r in data):
        return None
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for ax, (key, label) in zip(axes, PANELS):
        ax.plot(*mr.curve(data, key), marker=".", color=COLORS.get(run.parent.name, "tab:purple"))
        ax.set_xlabel("env steps")
        ax.set_ylabel(label)
    fig.suptitle(f"{run.parent.parent.name} / {run.parent.name} / {run.name}")
    return mr.save_figure(fig, run / "curves.png")


def plot(out: Path, name: str = "robot_curves.png") -> Path | None:
    """Eval success and final goal distance against env steps: one column per task, one line per run."""
    import matplotlib.pyplot as plt

    runs = sorted(out.glob("*/*/seed*/metrics.jsonl"))
    tasks = [t for t in TASKS if any(p.parent.parent.parent.name == t for p in runs)]
    tasks += sorted({p.parent.parent.parent.name for p in runs} - set(tasks))  # another task of one's own
    if not tasks:
        return None
    fig, axes = plt.subplots(2, len(tasks), figsize=(4.8 * len(tasks), 6.5), squeeze=False)
    variants = sorted({p.parent.parent.name for p in runs} - set(COLORS))  # e.g. oracle_sigma8: a colour each
    colors = {**COLORS, **{v: plt.cm.tab10(i % 10) for i, v in enumerate(variants)}}
    for col, task in enumerate(tasks):
        for metrics in runs:
            run = metrics.parent
            if run.parent.parent.name != task:
                continue
            data = mr.read_metrics(run)
            method = run.parent.name
            for row, (key, label) in enumerate(PANELS):
                axes[row][col].plot(*mr.curve(data, key), label=f"{method} {run.name}", color=colors[method], alpha=0.8)
                axes[row][col].set_ylabel(label)
        axes[0][col].set_title(task)
        axes[1][col].set_xlabel("env steps")
        axes[0][col].legend(fontsize=7)
    return mr.save_figure(fig, out / name)


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=Path.home() / "mural-runs" / "robot")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--report-only", action="store_true", help="tabulate the copies in --out only")
    parser.add_argument("--check-rows", type=int, default=None, metavar="K", help="re-run K epochs of each copy")
    parser.add_argument("--only", default="*", help="with --check-rows: a glob on <task>/<method>/seed<k>")
    args = parser.parse_args(argv)
    if args.check_rows is not None:
        return headline.check_rows(args.out, args.check_rows, only=args.only)
    if not args.report_only:
        headline.collect(args.runs, args.out)
    for metrics in sorted(args.out.glob("*/*/seed*/metrics.jsonl")):
        plot_run(metrics.parent)
    rows = headline.table(args.out)
    if rows:
        mr.write_rows(rows, args.out / "robot.csv")
        plot(args.out)
    return rows


if __name__ == "__main__":
    main()
