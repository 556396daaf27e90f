"""Env steps per second of every goal task (torchrl_mural.envs.tasks), random actions, SerialEnv of 1 and 4 envs.

    python benchmarks/task_steps.py [--steps 200] [--tasks sawyer_push ant_maze ...]

Each row times ``env.rollout(steps)`` of ``task.make_env(n)`` (SerialEnv, one process: the path of the training script's
collector, with every task transform) after one warm-up rollout, and reports ``n * steps / seconds`` and the one-time
cost of building the env and of making 150 goal examples. Writes ``benchmarks/results/task_steps.{md,json}`` with the
hardware named. The machine may be shared: the numbers are a lower bound, not a contract.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import torch

from torchrl_mural.benchmarking import cpu_model
from torchrl_mural.envs.tasks import available_tasks, get_task

RESULTS = Path(__file__).resolve().parent / "results"


def hardware() -> str:
    cpu = cpu_model()
    return (
        f"{cpu}; {os.cpu_count()} cores; {torch.get_num_threads()} torch threads; torch {torch.__version__}; "
        f"{platform.system()}"
    )


def bench(name: str, num_envs: int, steps: int) -> dict:
    task = get_task(name)
    start = time.perf_counter()
    env = task.make_env(num_envs, seed=0)
    build = time.perf_counter() - start
    env.rollout(min(steps, 20), break_when_any_done=False)  # warm-up
    start = time.perf_counter()
    env.rollout(steps, break_when_any_done=False)
    seconds = time.perf_counter() - start
    env.close()
    return {
        "task": name,
        "num_envs": num_envs,
        "steps": steps,
        "steps_per_s": num_envs * steps / seconds,
        "build_s": build,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description="goal-task env throughput")
    parser.add_argument("--steps", type=int, default=200, help="rollout length per env (default 200)")
    parser.add_argument("--tasks", nargs="*", default=None, help="task names (default: all)")
    parser.add_argument("--out", default=str(RESULTS / "task_steps"), help="output path without suffix")
    args = parser.parse_args()
    if args.steps < 1:
        raise SystemExit(f"--steps must be >= 1, got {args.steps}.")
    names = args.tasks or available_tasks()
    rows, examples = [], {}
    for name in names:
        start = time.perf_counter()
        get_task(name).goal_examples(150)
        examples[name] = time.perf_counter() - start
        for n in (1, 4):
            row = bench(name, n, args.steps)
            row["goal_examples_s"] = examples[name]
            rows.append(row)
            print(f"{name:28s} envs={n}  {row['steps_per_s']:8.0f} steps/s  (build {row['build_s']:.2f} s)", flush=True)
    hw = hardware()
    command = "python benchmarks/task_steps.py" + (f" --steps {args.steps}" if args.steps != 200 else "")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"hardware": hw, "command": command, "rows": rows}, indent=2) + "\n")
    lines = [
        "# Goal-task env throughput (random actions, SerialEnv, every task transform)",
        "",
        f"Hardware: {hw}. Command: `{command}`. The machine was shared with other jobs: lower bounds.",
        "",
        "| task | envs | env steps / s | build (s) | 150 goal examples (s) |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| `{r['task']}` | {r['num_envs']} | {r['steps_per_s']:.0f} | {r['build_s']:.2f} | "
            f"{r['goal_examples_s']:.2f} |"
        )
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
