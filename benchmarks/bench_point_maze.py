"""Environment steps per second of PointMazeEnv against a gymnasium-style single-env Python loop.

    python benchmarks/bench_point_maze.py [--quick]

Writes ``benchmarks/results/point_maze.{md,json}`` with the hardware named. Rows, side by side in one run:
- ``gymnasium env, numpy``: a gymnasium ``Env`` holding one point as a numpy array, the same sweep in numpy, stepped
  in a Python loop: what a classic single env (the authors' multiworld Point2D) costs per step.
- ``gymnasium env, pure-Python floats``: the same with plain floats, the fastest single-env loop we could write.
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
from tensordict import TensorDict

from torchrl_mural.benchmarking import cpu_model
from torchrl_mural.envs import PointMazeEnv, get_layout

RESULTS = Path(__file__).resolve().parent / "results"


class NumpyPointMaze(gym.Env):
    """One point as a numpy array, walls swept in numpy: a classic gymnasium env (like multiworld's Point2D)."""

    def __init__(self, layout: str = "zigzag") -> None:
        lay = get_layout(layout)
        self.boxes = lay.wall_boxes().numpy().astype(np.float64)
        self.start, self.boundary = np.asarray(lay.start, np.float64), lay.boundary
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = gym.spaces.Box(-4.0, 4.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = self.start.copy(), 0
        return self.pos.astype(np.float32), {}

    def step(self, action):
        target = np.clip(self.pos + 0.5 * np.clip(action, -1.0, 1.0), -self.boundary, self.boundary)
        p, d = self.pos, target - self.pos
        lo, hi = self.boxes[:, :2], self.boxes[:, 2:]
        for _ in range(3):
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (lo - p) / d, (hi - p) / d
            inside = (p > lo) & (p < hi)
            moving = d != 0
            t_min = np.where(moving, np.minimum(t1, t2), np.where(inside, -np.inf, np.inf))
            t_max = np.where(moving, np.maximum(t1, t2), np.where(inside, np.inf, -np.inf))
            t_enter, t_exit = t_min.max(1), t_max.min(1)
            hits = (t_enter < t_exit) & (t_enter < 1) & (t_exit > 0)
            if not hits.any():
                break
            wall = int(np.argmin(np.where(hits, np.maximum(t_enter, 0), np.inf)))
            t, axis = max(t_enter[wall], 0.0), int(np.argmax(t_min[wall]))
            new = p + t * d
            new[axis] = lo[wall, axis] if d[axis] > 0 else hi[wall, axis]
            d = (1 - t) * d
            d[axis] = 0.0
            p = new
        self.pos, self.t = p + d, self.t + 1
        return self.pos.astype(np.float32), 0.0, False, self.t >= 100, {}


class ScalarPointMaze(gym.Env):
    """One point, plain Python floats: the fastest single-env loop we could write (a stricter reference)."""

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
                break
            new = [p[0] + best * d[0], p[1] + best * d[1]]
            new[best_axis] = best_box[best_axis] if d[best_axis] > 0 else best_box[best_axis + 2]
            d = [(1 - best) * d[0], (1 - best) * d[1]]
            d[best_axis] = 0.0
            p = new
        self.pos, self.t = [p[0] + d[0], p[1] + d[1]], self.t + 1
        return np.asarray(self.pos, np.float32), 0.0, False, self.t >= 100, {}


def time_gym_loop(env_cls, steps: int) -> float:
    env = env_cls()
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 2))
    start = time.perf_counter()
    for a in actions:
        *_, truncated, _ = env.step(a)
        if truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def check_same_dynamics(steps: int = 300) -> float:
    """Max position gap between the references and PointMazeEnv on one random action sequence."""
    actions = np.random.default_rng(1).uniform(-1, 1, (steps, 2))
    torch_env = PointMazeEnv("zigzag", max_episode_steps=10**6)
    torch_env.reset()
    gap = 0.0
    refs = [NumpyPointMaze(), ScalarPointMaze()]
    for ref in refs:
        ref.reset(seed=0)
    for a in actions:
        out = torch_env.step(TensorDict({"action": torch.tensor(a, dtype=torch.float32)}, batch_size=()))
        pos = out["next", "position"].double().numpy()
        for ref in refs:
            obs, *_ = ref.step(a)
            gap = max(gap, float(np.abs(np.asarray(ref.pos, np.float64) - pos).max()))
    return gap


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
    cpu = cpu_model()
    return f"{cpu}; {torch.get_num_threads()} torch threads; torch {torch.__version__}; {platform.system()}"


def main() -> None:
    parser = argparse.ArgumentParser(description="PointMazeEnv throughput")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (about 20 s)")
    args = parser.parse_args()
    torch.set_flush_denormal(True)
    budget = 2e5 if args.quick else 2e6  # env steps per measurement
    rows = []
    gap = check_same_dynamics()
    loop_steps = int(2e4 if args.quick else 1e5)
    numpy_rate = time_gym_loop(NumpyPointMaze, loop_steps // 4)
    scalar_rate = time_gym_loop(ScalarPointMaze, loop_steps)
    rows.append({"method": "gymnasium env, numpy (1 env, Python loop)", "batch": 1, "steps_per_s": numpy_rate})
    rows.append({"method": "gymnasium env, pure-Python floats (1 env)", "batch": 1, "steps_per_s": scalar_rate})
    for bare in (False, True):
        name = "PointMazeEnv._step (bare)" if bare else "PointMazeEnv.step_and_maybe_reset"
        for batch in (1, 64, 4096, 65536):
            calls = int(max(20, min(2000, budget // batch)))
            rows.append({"method": name, "batch": batch, "steps_per_s": time_env(batch, calls, bare)})
    for row in rows:
        row["vs_numpy_loop"] = row["steps_per_s"] / numpy_rate
        row["vs_scalar_loop"] = row["steps_per_s"] / scalar_rate
    hw = hardware()
    lines = [
        "# PointMazeEnv throughput (zigzag, random actions)",
        "",
        f"Hardware: {hw}. Command: `python benchmarks/bench_point_maze.py{' --quick' if args.quick else ''}`.",
        "",
        f"The three implementations agree: max position gap {gap:.1e} over 300 random steps.",
        "",
        "| method | batch | env steps / s | × numpy gym loop | × pure-Python loop |",
        "|---|---:|---:|---:|---:|",
    ]
    lines += [
        f"| {r['method']} | {r['batch']} | {r['steps_per_s']:.3g} | {r['vs_numpy_loop']:.1f} | "
        f"{r['vs_scalar_loop']:.1f} |"
        for r in rows
    ]
    text = "\n".join(lines)
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "point_maze.md").write_text(text + "\n")
    (RESULTS / "point_maze.json").write_text(
        json.dumps({"hardware": hw, "quick": args.quick, "dynamics_gap": gap, "rows": rows}, indent=1)
    )


if __name__ == "__main__":
    main()
