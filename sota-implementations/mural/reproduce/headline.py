"""The headline runs (issue 19): MURAL, VICE and SAC-sparse on the zigzag and spiral mazes, collected and tabulated.

The runs themselves are long (up to the paper's 1M env steps), so they live outside
the work tree, e.g. ``$HOME/mural-runs/headline/<env>/<method>/seed<k>/``, and continue with ``resume=true``
(when the machine is kept: a new machine starts with an empty home, so collect and commit the metrics as you go):

    python sota-implementations/mural/mural.py preset=cpu env=zigzag_maze baseline=mural seed=0 num_threads=1 \\
        collector.total_frames=1000000 hydra.run.dir=$HOME/mural-runs/headline/zigzag_maze/mural/seed0 [resume=true]

``<method>`` is the baseline's name for runs at today's defaults (``mural/`` always holds the current default's
runs); a variant of a method or an earlier default gets its own folder name, e.g. ``mural_region_kernel`` (the
default before the fixed adaptation draw); its ``.hydra/overrides.yaml`` says what differs.

This script copies what the results keep of each run (``metrics.jsonl``, ``.hydra/``, the picture of its last
evaluation) to ``docs/results/headline/<env>/<method>/seed<k>/`` and writes the table (``headline.csv``: success
as the mean of the last 3 evaluations, first success, env steps and minutes of the run's own timers to the first
evaluation at the 80 % bar and to the third in a row, best distance, wall time) and the learning curves
(``headline_curves.png``: every run; ``headline_main.png``: MURAL at today's defaults, VICE and SAC-sparse) and the
side-by-side comparison at a common budget per maze (``headline_same_budget.csv``: seeds at the 80 % bar with what
each run had shown by then):

    python sota-implementations/mural/reproduce/headline.py --runs $HOME/mural-runs/headline
    python sota-implementations/mural/reproduce/headline.py --report-only      # from the copies alone
    python sota-implementations/mural/reproduce/headline.py --check-rows 2     # re-run 2 epochs of each copy

``--check-rows K`` re-runs the first K epochs of every committed run from its own ``.hydra/overrides.yaml`` (in a
temporary folder), plus an override for every config value that today's defaults would set otherwise than the run's
``.hydra/config.yaml`` records (a default changed since the run), and compares every metric except the timers
(``time/``, ``sys/``) with the committed rows: the script is deterministic on one CPU, so on the host that made a run
they must be equal; another CPU (e.g. AVX2 instead of AVX-512 kernels) rounds float32 differently, which
``max_relative_difference`` measures. The replays run
under the caller's environment (set it before starting the script), so ``ATEN_CPU_CAPABILITY=avx2`` on an AVX-512
AMD EPYC host gives the AVX2 kernels that made the EPYC host's runs (measured: identical rows; the ``host``
column names the kernels used). It writes
``reproducibility.csv`` next to the table.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import platform
import shutil
import tempfile
from pathlib import Path

import yaml

import method_runs as mr

from torchrl_mural.benchmarking import cpu_model, kernel_isa

OUT = mr.REPO / "docs" / "results" / "headline"
METHODS = ("mural", "vice", "sac_sparse")
# overrides that mr.run_method sets itself (the run folder is a Hydra override, not in overrides.yaml)
_REPLAY_DROPS = ("collector.total_frames=", "num_threads=", "resume=")
_NOT_PINNED = tuple(drop.rstrip("=") for drop in _REPLAY_DROPS)  # nor pinned from config.yaml
_NOT_COMPARED = ("time/", "sys/")
# Keys added after some committed runs whose default no longer gives the behaviour from before they existed.
_BEFORE_IT_EXISTED = {
    "env.goal_example_radius": None,  # the layout's 0.05 disc
    "baseline.reward_cache": None,  # exact labels
    "classifier.adaptation_mode": "shared",
    "classifier.query_draw": "resample",  # a fresh adaptation draw per call
    "optim.loss": "sac",  # TorchRL's SACLoss
    "optim.lean_twin_critics": True,  # LeanSACLoss's critics as one critic's copies (its runs before the fix)
    "env.task_options.actuator_gear": 150.0,  # the ant's runs before the authors' gear: gymnasium's model
}


def collect(runs: Path, out: Path) -> list[Path]:
    """Copy ``metrics.jsonl``, ``.hydra/`` and the last picture of every ``<env>/<method>/seed<k>`` under ``runs``."""
    copied = []
    for metrics in sorted(runs.glob("*/*/seed*/metrics.jsonl")):
        run = metrics.parent
        dest = out / run.relative_to(runs)
        committed, ours = _run_overrides(dest), _run_overrides(run)
        if committed is not None and committed != ours:
            raise ValueError(
                f"{dest} holds another run than {run} (overrides {committed} vs {ours}); "
                "give one of them its own method folder."
            )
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


def _run_overrides(run: Path) -> list[str] | None:
    """The run's overrides less those that continue or re-thread it (frames, threads, resume); None: no record."""
    path = run / ".hydra" / "overrides.yaml"
    if not path.exists():
        return None
    return [o for o in yaml.safe_load(path.read_text()) or [] if not o.lstrip("+~").startswith(_REPLAY_DROPS)]


def first_success(rows: list[dict]) -> int | None:
    """Env steps at the first evaluation with success (None: never)."""
    return next((r["frames"] for r in rows if r.get("eval/success_rate", 0) > 0), None)


def last_success(rows: list[dict], k: int = 3, budget: int | None = None) -> float:
    """Mean eval success over the last ``k`` evaluations (the issue's success measure); with ``budget``, over the
    last ``k`` evaluations at or before that many env steps (what the run had shown by then)."""
    frames, success = mr.curve(rows, "eval/success_rate")
    if budget is not None:
        success = [s for f, s in zip(frames, success) if f <= budget]
    return round(sum(success[-k:]) / len(success[-k:]), 3) if success else float("nan")


def time_to_bar(rows: list[dict], in_a_row: int = 1, bar: float = 0.8) -> tuple[int | None, float | None]:
    """:func:`method_runs.time_to_bar` in env steps and minutes (every ``time/`` phase: collection, SAC, classifier,
    eval...)."""
    frames, seconds = mr.time_to_bar(rows, in_a_row, bar)
    return frames, None if seconds is None else round(seconds / 60, 1)


def table(out: Path) -> list[dict]:
    rows = []
    for metrics in sorted(out.glob("*/*/seed*/metrics.jsonl")):
        run = metrics.parent
        data = mr.read_metrics(run)
        if not any("eval/success_rate" in r for r in data):
            continue
        env, method = run.parent.parent.name, run.parent.name
        summary = mr.eval_summary(data)
        rows.append(
            {
                "env": env,
                "method": method,
                "seed": run.name.removeprefix("seed"),
                "frames": summary["frames"],
                "success_last3": last_success(data),
                "first_success_frames": first_success(data),
                **dict(zip(("bar_frames", "bar_minutes"), time_to_bar(data))),
                **dict(zip(("bar3_frames", "bar3_minutes"), time_to_bar(data, in_a_row=3))),
                "best_final_distance": summary["best_final_distance"],
                "last_final_distance": summary["last_final_distance"],
                "train_hours": round(summary["train_seconds"] / 3600, 2),
                "hardware": (
                    f"{platform.machine()} CPU, 1 thread per run, 2 to 6 runs sharing 2 vCPUs (docs/results.md)"
                ),
            }
        )
    return rows


# The common budgets per maze of the side-by-side comparison: what every baseline seed ran to (200k zigzag, 160k
# spiral) and, on the zigzag, 240k: the first evaluation from which all three MURAL seeds stay at the bar (every
# baseline seed ran that far; a seed that stopped earlier would be named short there).
BUDGETS = {"zigzag_maze": (200_000, 240_000), "spiral_maze": (160_000,)}
SUCCESS_BAR = 0.8  # the bar on the mean of the last 3 evaluations


def same_budget(
    rows: list[dict],
    out: Path,
    budgets: dict[str, int | tuple[int, ...]] = BUDGETS,
    methods: tuple[str, ...] | None = None,
) -> list[dict]:
    """One row per (env, budget, method): how many seeds meet the success bar with what they had shown at that
    budget, judged on each run's own evaluations up to that step (a run stopped earlier is counted as it stands and
    named in ``short_seeds``), and the closest any of those evaluations came to the goal; ``rows`` are
    :func:`table`'s, ``budgets`` one env-step count or several per env."""
    summary = []
    for env, env_budgets in budgets.items():
        for budget in (env_budgets,) if isinstance(env_budgets, int) else env_budgets:
            for method in sorted({r["method"] for r in rows if r["env"] == env}):
                if methods is None or method in methods:
                    summary.append(_at_budget(rows, out, env, method, budget))
    return summary


def _at_budget(rows: list[dict], out: Path, env: str, method: str, budget: int) -> dict:
    seeds = sorted(r["seed"] for r in rows if r["env"] == env and r["method"] == method)
    at_budget, short, firsts, closest = [], [], [], []
    for seed in seeds:
        data = mr.read_metrics(out / env / method / f"seed{seed}")
        at_budget.append(last_success(data, budget=budget))
        if data[-1]["frames"] < budget:
            short.append(f"{seed} ({data[-1]['frames'] // 1000}k)")
        first = first_success([r for r in data if r["frames"] <= budget])
        firsts.append("-" if first is None else f"{first // 1000}k")
        frames, distances = mr.curve(data, "eval/final_distance")
        distances = [d for f, d in zip(frames, distances) if f <= budget]
        closest.append(f"{min(distances):.2f}" if distances else "-")
    return {
        "env": env,
        "method": method,
        "budget_frames": budget,
        "seeds": len(seeds),
        "seeds_at_bar": sum(s >= SUCCESS_BAR for s in at_budget),
        "success_last3_per_seed": " ".join(f"{s:.2f}" for s in at_budget),
        "first_success_per_seed": " ".join(firsts),
        "closest_distance_per_seed": " ".join(closest),
        "short_seeds": " ".join(short),
    }


# The configuration each method's headline curve shows (headline_main.png): MURAL at today's defaults (the `mural`
# folder always holds the current default's runs; earlier defaults keep named folders) against the baselines with
# the same learner.
MAIN_METHODS = ("mural", "vice", "sac_sparse")


def plot(out: Path, methods: tuple[str, ...] | None = None, name: str = "headline_curves.png") -> Path | None:
    """Eval success and final distance against env steps, one column per env; ``methods``: only these folders."""
    import matplotlib.pyplot as plt

    runs = [
        path
        for path in sorted(out.glob("*/*/seed*/metrics.jsonl"))
        if methods is None or path.parent.parent.name in methods
    ]
    envs = sorted({p.parent.parent.parent.name for p in runs})
    if not envs:
        return None
    fig, axes = plt.subplots(2, len(envs), figsize=(5.5 * len(envs), 6.5), squeeze=False)
    colors = {"mural": "tab:blue", "mural_region_kernel": "tab:green", "vice": "tab:orange", "sac_sparse": "tab:grey"}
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
    return mr.save_figure(fig, out / name)


def replay_overrides(run: Path) -> list[str]:
    """The run's own overrides, less those ``mr.run_method`` sets (frames, threads, resume), plus ``key=value`` for
    every config leaf whose value in the run's ``config.yaml`` differs from what those overrides compose to today."""
    kept = _run_overrides(run) or []
    recorded = _leaves(yaml.safe_load((run / ".hydra" / "config.yaml").read_text()))
    today = _leaves(_compose(kept))
    # A key added to the config since the run behaves as before it existed at its value in _BEFORE_IT_EXISTED
    # (whose default has changed since), else at today's default.
    recorded.update({key: value for key, value in _BEFORE_IT_EXISTED.items() if key not in recorded})
    pins = [
        f"{key}={_hydra_value(value)}"
        for key, value in recorded.items()
        if key in today and today[key] != value and not key.startswith(_NOT_PINNED)
    ]
    return kept + pins


def _compose(overrides: list[str]) -> dict:
    """The config ``mural.py`` would run with these overrides, unresolved (as Hydra saves ``config.yaml``)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(mr.REPO / "conf"), version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="config", overrides=overrides), resolve=False)


def _leaves(tree: dict, prefix: str = "") -> dict:
    """``{"a.b.c": value}`` for every leaf of a nested dict (lists and empty dicts are leaves)."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict) and value:
            out.update(_leaves(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _hydra_value(value) -> str:
    """A value in Hydra's override grammar: null, true/false, numbers, [lists], quoted strings."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_hydra_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{_hydra_value(v)}" for k, v in value.items()) + "}"
    text = str(value).replace("\\", "\\\\").replace("'", "\\'")
    return f"'{text}'"


def compare_rows(committed: list[dict], replayed: list[dict], epochs: int) -> tuple[str | None, float, list[str]]:
    """Compare the first ``epochs`` rows on the committed run's metrics (timers aside): where they first differ
    (``None``: nowhere), the largest relative difference of a metric, and the metrics only the replay logs (added to
    the script after the run; a run also evaluates after its last epoch, so these include eval metrics)."""
    if len(committed) < epochs or len(replayed) < epochs:
        return f"rows: {len(committed)} committed, {len(replayed)} replayed, {epochs} wanted", float("nan"), []
    first, largest, added = None, 0.0, set()
    for old, new in zip(committed[:epochs], replayed[:epochs]):
        added |= {key for key in set(new) - set(old) if not key.startswith(_NOT_COMPARED)}
        for key in sorted(old):
            a, b = old[key], new.get(key)
            if key.startswith(_NOT_COMPARED) or a == b:
                continue
            first = first or f"epoch {old.get('epoch')}: {key} {a!r} -> {b!r}"
            numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (a, b))
            largest = max(largest, abs(a - b) / max(abs(a), abs(b)) if numeric else float("inf"))
    return first, largest, sorted(added)


def check_rows(out: Path, epochs: int, work: Path | None = None, only: str = "*") -> list[dict]:
    """Re-run the first ``epochs`` epochs of every committed run under ``out`` whose ``<env>/<method>/seed<k>`` name
    matches the glob ``only``, and compare them (see the module doc). Rows of runs not re-run stay in the csv."""
    if isinstance(epochs, bool) or not isinstance(epochs, int) or epochs < 1:
        raise ValueError(f"epochs must be an int >= 1, got {epochs!r}.")
    results = []
    with tempfile.TemporaryDirectory(dir=work) as tmp:
        for metrics in sorted(out.glob("*/*/seed*/metrics.jsonl")):
            run = metrics.parent
            name = "/".join(run.relative_to(out).parts)
            if not fnmatch.fnmatch(name, only) or not (run / ".hydra" / "config.yaml").exists():
                continue
            config = yaml.safe_load((run / ".hydra" / "config.yaml").read_text())
            frames = epochs * int(config["collector"]["frames_per_batch"])
            replayed = mr.run_method(Path(tmp) / name, replay_overrides(run), frames)
            difference, largest, added = compare_rows(mr.read_metrics(run), replayed, epochs)
            results.append(
                {
                    "run": name,
                    "epochs": epochs,
                    "identical": difference is None,
                    "max_relative_difference": largest,
                    "first_difference": difference or "",
                    "metrics_only_in_replay": " ".join(added),
                    "host": f"{cpu_model()}, {kernel_isa()} kernels",
                }
            )
    if results:
        csv_path = out / "reproducibility.csv"
        earlier = list(csv.DictReader(csv_path.open())) if csv_path.exists() else []
        kept = [r for r in earlier if r["run"] not in {new["run"] for new in results}]
        rows = [{key: row.get(key, "") for key in results[0]} for row in kept + results]
        mr.write_rows(sorted(rows, key=lambda r: r["run"]), csv_path)
    return results


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=Path.home() / "mural-runs" / "headline")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--report-only", action="store_true", help="tabulate the copies in --out only")
    parser.add_argument(
        "--check-rows",
        type=int,
        default=None,
        metavar="K",
        help="re-run the first K epochs of each copy in --out and compare its rows",
    )
    parser.add_argument(
        "--only", default="*", help="with --check-rows: the runs to re-run, a glob on <env>/<method>/seed<k>"
    )
    args = parser.parse_args(argv)
    if args.check_rows is not None:
        return check_rows(args.out, args.check_rows, only=args.only)
    if not args.report_only:
        collect(args.runs, args.out)
    rows = table(args.out)
    if rows:
        mr.write_rows(rows, args.out / "headline.csv")
        if summary := same_budget(rows, args.out):
            mr.write_rows(summary, args.out / "headline_same_budget.csv")
        plot(args.out)
        plot(args.out, MAIN_METHODS, "headline_main.png")
    return rows


if __name__ == "__main__":
    main()
