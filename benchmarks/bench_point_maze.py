"""Environment steps per second of PointMazeEnv against a gymnasium-style single-env Python loop.

    python benchmarks/bench_point_maze.py [--quick]

Writes ``benchmarks/results/point_maze.{md,json}`` with the hardware named. Rows, side by side in one run:
- ``gym loop``: a gymnasium ``Env`` holding one point, stepped in a Python loop (scalar Python dynamics, the same
  sweep as ours), i.e. what the authors' multiworld env costs per step.
- ``PointMazeEnv.step_and_maybe_reset``: the TorchRL path a collector uses (random actions, auto partial resets).
- ``PointMazeEnv._step``: the bare batched dynamics + ground truth, without TorchRL's wrapper.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from torchrl_mural.envs import PointMazeEnv, get_layout

RESULTS = Path(__file__).resolve().parent / "results"


class ScalarPointMaze(gym.Env):
    """One point, plain Python floats: the per-step cost of a classic single-env implementation."""

    def __init__(self, layout: str = "zigzag") -> None:
        lay = get_layout(layout)
        self.boxes = lay.wall_boxes().tolist()
        self.start, self.boundary = lay.start, lay.boundary
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = gym.spaces.Box(-4.0, 4.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = list(self.start), 0
        return np.asarray(self.pos, np.float32), {}

    def step(self, action):
        b = self.boundary
        d = [max(-b, min(b, self.pos[i] + 0.5 * max(-1.0, min(1.0, float(action[i]))))) - self.pos[i] for i in (0, 1)]
        p = self.pos
        for _ in range(3):
            best, best_axis, best_box = math.inf, 0, None
            for box in self.boxes:
                t_enter, t_exit, axis = -math.inf, math.inf, 0
                for i in (0, 1):
                    lo, hi = box[i], box[i + 2]
                    if d[i] == 0:
                        if not lo < p[i] < hi:
                            t_enter = math.inf
                        continue
                    t1, t2 = (lo - p[i]) / d[i], (hi - p[i]) / d[i]
                    if min(t1, t2) > t_enter:
                        t_enter, axis = min(t1, t2), i
                    t_exit = min(t_exit, max(t1, t2))
                if t_enter < t_exit and t_enter < 1 and t_exit > 0 and max(t_enter, 0) < best:
                    best, best_axis, best_box = max(t_enter, 0), axis, box
            if best_box is None:
                p = [p[0] + d[0], p[1] + d[1]]
                break
            new = [p[0] + best * d[0], p[1] + best * d[1]]
            new[best_axis] = best_box[best_axis] if d[best_axis] > 0 else best_box[best_axis + 2]
            d = [(1 - best) * d[0], (1 - best) * d[1]]
            d[best_axis] = 0.0
            p = new
        self.pos, self.t = p, self.t + 1
        return np.asarray(p, np.float32), 0.0, False, self.t >= 100, {}


def time_gym_loop(steps: int) -> float:
    env = ScalarPointMaze()
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 2))
    start = time.perf_counter()
    for a in actions:
        *_, truncated, _ = env.step(a)
        if truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def time_env(batch: int, calls: int, bare: bool) -> float:
    env = PointMazeEnv("zigzag", batch_size=(batch,), seed=0)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    actions = torch.rand(8, batch, 2, generator=gen) * 2 - 1
    for i in range(3):  # warm-up
        td["action"] = actions[i % 8]
        td = env._step(td) if bare else env.step_and_maybe_reset(td)[1]
    start = time.perf_counter()
    for i in range(calls):
        if bare:
            env._step(td.set("action", actions[i % 8]))
        else:
            td["action"] = actions[i % 8]
            _, td = env.step_and_maybe_reset(td)
    return batch * calls / (time.perf_counter() - start)


def hardware() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}; {torch.get_num_threads()} torch threads; torch {torch.__version__}; {platform.system()}"


def main() -> None:
    parser = argparse.ArgumentParser(description="PointMazeEnv throughput")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (about 20 s)")
    args = parser.parse_args()
    torch.set_flush_denormal(True)
    budget = 2e5 if args.quick else 2e6  # env steps per measurement
    rows = []
    gym_rate = time_gym_loop(int(2e4 if args.quick else 1e5))
    rows.append({"method": "gym loop (1 env, Python)", "batch": 1, "steps_per_s": gym_rate})
    for bare in (False, True):
        name = "PointMazeEnv._step (bare)" if bare else "PointMazeEnv.step_and_maybe_reset"
        for batch in (1, 64, 4096, 65536):
            calls = int(max(20, min(2000, budget // batch)))
            rows.append({"method": name, "batch": batch, "steps_per_s": time_env(batch, calls, bare)})
    for row in rows:
        row["vs_gym_loop"] = row["steps_per_s"] / gym_rate
    hw = hardware()
    lines = [
        "# PointMazeEnv throughput (zigzag, random actions)",
        "",
        f"Hardware: {hw}. Command: `python benchmarks/bench_point_maze.py{' --quick' if args.quick else ''}`.",
        "",
        "| method | batch | env steps / s | × gym loop |",
        "|---|---:|---:|---:|",
    ]
    lines += [f"| {r['method']} | {r['batch']} | {r['steps_per_s']:.3g} | {r['vs_gym_loop']:.1f} |" for r in rows]
    text = "\n".join(lines)
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "point_maze.md").write_text(text + "\n")
    (RESULTS / "point_maze.json").write_text(json.dumps({"hardware": hw, "quick": args.quick, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
