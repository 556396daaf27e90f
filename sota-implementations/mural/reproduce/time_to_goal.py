"""Minutes to the zigzag goal in one host's conditions (issue 36): the committed headline runs' own timers, rescaled
to the epoch cost that the same default has on one host, where both defaults ran side by side.

The headline runs of the two defaults ran on different hosts and days, so their own minutes mix host speeds. Every
run replays bit for bit (``headline.py --check-rows``), so the env steps at which a run reaches the bar are the same
on any host; only the minutes change. ``docs/results/schedule_same_host/<default>/seed0`` holds the first 50 epochs
of each default run at the same time on one host. Each headline run's minutes to the bar are scaled by that host's
median epoch cost over its own (epochs 11-50 of both: past the random initial steps and the first classifier fits):

    python sota-implementations/mural/reproduce/time_to_goal.py     # docs/results/schedule_same_host/time_to_goal.csv

Columns per run: env steps and the run's own minutes (every ``time/`` phase, as ``headline.py`` counts them) to the
first evaluation at the 80 % bar and to the third in a row, the two median epoch costs, and the minutes at the
same-host cost. The summary rows give the medians over seeds per default and their ratio (the issue's measure), and
the ratio of the product of two medians (env steps × same-host epoch cost) for comparison.

Examples:
    >>> rows = rescaled_runs(HEADLINE, SAME_HOST)   # doctest: +SKIP
    >>> summary(rows)["minutes_ratio"]              # doctest: +SKIP
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import method_runs as mr

HEADLINE = mr.REPO / "docs" / "results" / "headline" / "zigzag_maze"
SAME_HOST = mr.REPO / "docs" / "results" / "schedule_same_host"
# same-host folder -> headline folder of that default's runs; the first is compared with the second
DEFAULTS = {"current_default": "mural", "previous_default": "mural_region_kernel"}
EPOCHS = (10, 50)  # rows [10, 50): epochs 11-50


def median_epoch_seconds(rows: list[dict], epochs: tuple[int, int] = EPOCHS) -> float:
    """Median over ``rows[epochs[0]:epochs[1]]`` of an epoch's seconds (the sum of its ``time/`` phases)."""
    start, stop = epochs
    if len(rows) < stop:
        raise ValueError(f"epochs={epochs} needs at least {stop} logged epochs; the run has {len(rows)}")
    return statistics.median(mr.train_seconds([r]) for r in rows[start:stop])


def rescaled_runs(headline: Path, same_host: Path, defaults: dict[str, str] = DEFAULTS, bar: float = 0.8) -> list[dict]:
    """One row per committed run of each default: steps and minutes to the bar, own and at the same-host cost."""
    rows = []
    for label, folder in defaults.items():
        host_epoch = median_epoch_seconds(mr.read_metrics(same_host / label / "seed0"))
        runs = sorted((int(run.name[4:]), run) for run in (headline / folder).glob("seed*"))
        if not runs:
            raise FileNotFoundError(f"no {headline / folder}/seed<k> runs for the default {label!r}")
        for seed, run in runs:
            metrics = mr.read_metrics(run)
            own_epoch = median_epoch_seconds(metrics)
            row = {"default": label, "folder": folder, "seed": seed}
            for name, in_a_row in (("bar", 1), ("bar3", 3)):
                frames, seconds = mr.time_to_bar(metrics, in_a_row, bar)
                row[f"{name}_frames"] = frames
                minutes = None if seconds is None else seconds / 60
                row[f"{name}_own_minutes"] = None if minutes is None else round(minutes, 1)
                row[f"{name}_host_minutes"] = None if minutes is None else round(minutes * host_epoch / own_epoch, 1)
            row.update(own_epoch_seconds=round(own_epoch, 2), host_epoch_seconds=round(host_epoch, 2))
            rows.append(row)
    return rows


def summary(rows: list[dict], defaults: dict[str, str] = DEFAULTS) -> dict:
    """Medians over seeds per default (runs that never reach the bar count as missing: an error) and the ratios of
    the first default to the second."""
    medians = {}
    for label in defaults:
        mine = [r for r in rows if r["default"] == label]
        missing = [r["seed"] for r in mine if r["bar_frames"] is None]
        if missing:
            raise ValueError(f"{label}: seeds {missing} never reach the bar; a median of minutes to it is undefined")
        medians[label] = {
            key: statistics.median(r[key] for r in mine) for key in ("bar_frames", "bar_host_minutes")
        } | {"host_epoch_seconds": mine[0]["host_epoch_seconds"]}
    new, old = (medians[label] for label in defaults)
    epoch_ratio = new["host_epoch_seconds"] / old["host_epoch_seconds"]
    frames_ratio = new["bar_frames"] / old["bar_frames"]
    return {
        "medians": medians,
        "minutes_ratio": round(new["bar_host_minutes"] / old["bar_host_minutes"], 3),
        "frames_ratio": round(frames_ratio, 3),
        "epoch_ratio": round(epoch_ratio, 3),
        "product_ratio": round(frames_ratio * epoch_ratio, 3),
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--headline", type=Path, default=HEADLINE, help="a maze's headline folder")
    parser.add_argument("--same-host", type=Path, default=SAME_HOST, help="<default>/seed0 runs made side by side")
    parser.add_argument("--out", type=Path, default=SAME_HOST / "time_to_goal.csv")
    args = parser.parse_args(argv)
    rows = mr.write_rows(rescaled_runs(args.headline, args.same_host), args.out)
    result = summary(rows)
    for label, medians in result["medians"].items():
        print(f"{label}: median {medians['bar_frames']:.0f} env steps, {medians['bar_host_minutes']:.1f} minutes")
    print(
        f"minutes to the bar: {result['minutes_ratio']}x (env steps {result['frames_ratio']}x, same-host epoch "
        f"{result['epoch_ratio']}x, their product {result['product_ratio']}x)"
    )
    return result


if __name__ == "__main__":
    main()
