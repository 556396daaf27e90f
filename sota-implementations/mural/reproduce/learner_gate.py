"""The learner gate (issue 17): SAC on the privileged oracle reward, raw vs encoded inputs and other learner options.

    python sota-implementations/mural/reproduce/learner_gate.py                      # every config, 3 seeds, 2 mazes
    python sota-implementations/mural/reproduce/learner_gate.py --worker 0/2 &       # two processes share the
    python sota-implementations/mural/reproduce/learner_gate.py --worker 1/2         # job list (one thread each)
    python sota-implementations/mural/reproduce/learner_gate.py --report-only        # table + picture of what exists
    python sota-implementations/mural/reproduce/learner_gate.py --fast --out /tmp/gate

``baseline=oracle`` rewards ``-0.25 * maze distance`` of the next state: a perfect dense reward, so what is measured is
the learner alone. Every config starts from the cpu preset with one SAC update per env step; ``CONFIGS`` adds its own
overrides; the networks are (128, 128) (see COMMON). Zigzag runs get 30k env steps, spiral runs 50k (the issue's gate).
Writes under ``--out``:

* ``learner_gate.csv``: per config, maze and seed: the first env step with eval success >= 0.8, the mean eval
  success of the last 3 evaluations, the eval final distance at fixed steps, and the wall time;
* ``learner_gate_summary.csv``: per config and maze, seeds that passed and the median first-success step;
* ``learner_gate_curves.png``: eval final maze distance over env steps, one panel per maze.

Runs go to ``--runs`` as ``<config>_<env>_seed<s>`` (resumable: finished runs are skipped).
"""

from __future__ import annotations

import method_runs as mr  # first: it selects matplotlib's Agg backend
import matplotlib.pyplot as plt

# (128, 128): at (256, 256) one SAC update costs ~35 ms on one thread here (35 s per 1000-step epoch).
COMMON = [
    "baseline=oracle",
    "network.hidden_sizes=[128,128]",
    "optim.utd_ratio=1.0",
    "eval.every_epochs=1",
    "eval.pictures=false",
]
FOURIER = ["network.encoding=fourier"]
SAC = "optim.loss=sac"  # TorchRL's SACLoss, as the committed gate runs before issue 36 (the default is lean_sac)
CONFIGS = {
    "raw": ["network.encoding=none", SAC],
    "fourier32_s1": [*FOURIER, SAC],
    "fourier32_s0.5": [*FOURIER, SAC, "network.fourier.sigma=0.5"],
    "fourier32_s2": [*FOURIER, SAC, "network.fourier.sigma=2.0"],
    "fourier64_s1": [*FOURIER, SAC, "network.fourier.num_features=64"],
    "fourier32_s1_ln": [*FOURIER, SAC, "network.critic_layer_norm=true"],
    "fourier32_s1_lr1e-3": [*FOURIER, SAC, "optim.lr=1e-3"],
    # Issue 36's update schedules: LeanSACLoss (SACLoss's losses, cheaper steps) at fewer updates per env step.
    "lean_utd1": [*FOURIER, "optim.loss=lean_sac"],
    "lean_utd0.5": [*FOURIER, "optim.loss=lean_sac", "optim.utd_ratio=0.5"],
    "lean_utd0.25": [*FOURIER, "optim.loss=lean_sac", "optim.utd_ratio=0.25"],
    "lean_utd0.25_b512": [*FOURIER, "optim.loss=lean_sac", "optim.utd_ratio=0.25", "optim.batch_size=512"],
    # TorchRL's CrossQLoss (no target networks, batch-renormalised critic, the actor every 3rd update): fewer updates?
    "crossq_utd1": [*FOURIER, "optim.loss=crossq"],
    "crossq_utd0.25": [*FOURIER, "optim.loss=crossq", "optim.utd_ratio=0.25"],
}
FRAMES = {"zigzag_maze": 30_000, "spiral_maze": 50_000}
CHECKPOINTS = (10_000, 20_000, 30_000, 50_000)  # eval distance reported at these steps (when reached)


def first_success(rows: list[dict], threshold: float = 0.8) -> int | None:
    for r in rows:
        if r.get("eval/success_rate", 0.0) >= threshold:
            return r["frames"]
    return None


def distance_at(rows: list[dict], frames: int) -> float | None:
    evals = [r for r in rows if "eval/final_distance" in r and r["frames"] <= frames]
    return round(evals[-1]["eval/final_distance"], 2) if evals and rows[-1]["frames"] >= frames else None


CORE = ("raw", "fourier32_s1")  # on every maze; the other configs on the zigzag maze unless --variants-everywhere


def jobs(args) -> list[tuple[str, str, int]]:
    """(config, env, seed) in priority order: the core configs on every maze first, then the variants."""
    core = [c for c in args.configs if c in CORE]
    variants = [c for c in args.configs if c not in CORE]
    variant_mazes = args.mazes if args.variants_everywhere else [m for m in args.mazes if m == "zigzag_maze"]
    out = [(c, env, s) for env in args.mazes for c in core for s in args.seeds]
    return out + [(c, env, s) for env in variant_mazes for c in variants for s in args.seeds]


def main(argv=None) -> list[dict]:
    parser = mr.arg_parser(__doc__, "runs_learner_gate")
    parser.set_defaults(out=mr.REPO / "docs" / "results" / "learner_gate")
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS), metavar="CONFIG")
    parser.add_argument("--mazes", nargs="+", default=list(FRAMES), choices=list(FRAMES))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--worker", default="0/1", help="i/n: run every n-th job starting at i (to share cores)")
    parser.add_argument("--variants-everywhere", action="store_true", help="variants on the spiral maze too")
    parser.add_argument(
        "--jobs",
        nargs="+",
        default=None,
        metavar="CONFIG:ENV:SEED",
        help="run exactly these jobs, in this order (instead of --worker's share)",
    )
    parser.add_argument("--report-only", action="store_true", help="no training: tabulate the finished runs")
    args = parser.parse_args(argv)
    runs = args.runs or args.out / "runs_learner_gate"
    index, count = (int(v) for v in args.worker.split("/"))
    todo = jobs(args)
    if not args.report_only:
        mine = todo[index::count]
        if args.jobs:
            mine = [(c, e, int(s)) for c, e, s in (job.split(":") for job in args.jobs)]
            unknown = [c for c, _, _ in mine if c not in CONFIGS]
            if unknown:
                parser.error(f"unknown configs in --jobs: {unknown}; available: {list(CONFIGS)}")
        for config, env, seed in mine:
            preset, frames = mr.budget(args) if args.fast else (["preset=cpu"], FRAMES[env])
            overrides = [
                f"env={env}",
                *preset,
                *COMMON,
                *CONFIGS[config],
                f"seed={seed}",
                "logger=csv",
                *args.overrides,
            ]
            mr.run_method(runs / f"{config}_{env}_seed{seed}", overrides, frames)
            print(f"done {config} {env} seed {seed}", flush=True)
        if count > 1 or args.jobs:
            return []
    rows, series = [], {}
    for config, env, seed in todo:
        metrics = mr.read_metrics(runs / f"{config}_{env}_seed{seed}")
        if not any("eval/success_rate" in r for r in metrics):  # not started, or no evaluation yet
            continue
        series[(config, env, seed)] = metrics
        evals = [r["eval/success_rate"] for r in metrics if "eval/success_rate" in r]
        rows.append(
            {
                "config": config,
                "env": env,
                "seed": seed,
                "frames": metrics[-1]["frames"],
                "first_success_step": first_success(metrics),
                "seconds_to_first_success": mr.time_to_bar(metrics)[1],
                "last3_eval_success": round(sum(evals[-3:]) / len(evals[-3:]), 3),
                **{f"distance_at_{f // 1000}k": distance_at(metrics, f) for f in CHECKPOINTS},
                "train_seconds": mr.train_seconds(metrics),
            }
        )
    if not rows:
        raise SystemExit(f"no finished runs under {runs}")
    mr.write_rows(summarise(rows), args.out / "learner_gate_summary.csv")
    plot_curves(series, args.out / "learner_gate_curves.png")
    return mr.write_rows(rows, args.out / "learner_gate.csv")


def summarise(rows: list[dict]) -> list[dict]:
    """Per config and maze: seeds run, seeds with eval success >= 0.8 within the gate's budget, median step."""
    out = []
    for key in dict.fromkeys((r["config"], r["env"]) for r in rows):
        group = [r for r in rows if (r["config"], r["env"]) == key]
        steps = sorted(r["first_success_step"] for r in group if r["first_success_step"] is not None)
        seconds = sorted(r["seconds_to_first_success"] for r in group if r.get("seconds_to_first_success") is not None)
        out.append(
            {
                "config": key[0],
                "env": key[1],
                "seeds": len(group),
                "seeds_passed": len(steps),
                "median_first_success_step": steps[len(steps) // 2] if steps else None,
                "median_seconds_to_first_success": seconds[len(seconds) // 2] if seconds else None,
                "mean_last3_eval_success": round(sum(r["last3_eval_success"] for r in group) / len(group), 3),
                "mean_train_seconds": round(sum(r["train_seconds"] for r in group) / len(group)),
            }
        )
    return out


def plot_curves(series: dict, path) -> None:
    """One panel per maze: eval final maze distance over env steps, a colour per config, a line style per seed."""
    envs = list(dict.fromkeys(env for _, env, _ in series))
    configs = list(dict.fromkeys(c for c, _, _ in series))
    fig, axes = plt.subplots(1, len(envs), figsize=(6.5 * len(envs), 4.2), squeeze=False)
    for (config, env, seed), metrics in series.items():
        ax = axes[0][envs.index(env)]
        ax.plot(
            *mr.curve(metrics, "eval/final_distance"),
            color=f"C{configs.index(config) % 10}",
            ls=["-", "--", ":", "-."][seed % 4],
            lw=1.2,
            label=config if seed == 0 else None,
        )
    for env, ax in zip(envs, axes[0]):
        ax.set_title(f"{env}: SAC on the oracle reward")
        ax.set_xlabel("env steps")
        ax.set_ylabel("eval final maze distance")
        ax.axhline(0.5, color="grey", lw=0.8, ls="--")
        ax.legend(fontsize=7)
    mr.save_figure(fig, path)


if __name__ == "__main__":
    main()
