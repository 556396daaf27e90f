"""The batch variance inside CrossQ's critic: ``Tensor.var`` against the mean squared centred batch, and a
``CappedBatchRenorm1d`` training forward + backward against TorchRL's ``BatchRenorm1d``, alone and under ``vmap``
over the two critics as ``CrossQLoss`` calls them.

    python benchmarks/bench_batch_renorm.py      # prints the table, writes benchmarks/results/bench_batch_renorm.md

Medians of interleaved calls on one thread (a (512, 128) batch: CrossQ's joined (s, a) and (s', a') of batch 256).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import torch
from torchrl.modules import BatchRenorm1d

from torchrl_mural.benchmarking import cpu_model
from torchrl_mural.modules import CappedBatchRenorm1d


def _variance_var(x):
    return x.var(0, unbiased=False)


def _variance_centred(x):
    return (x - x.mean(0)).square().mean(0)


def _norm_step(norm):
    def step(x):
        x = x.detach().requires_grad_()
        norm(x).square().sum().backward()

    return step


def rows(repeats: int) -> list[dict]:
    torch.manual_seed(0)
    x = torch.randn(512, 128)
    pair = torch.randn(2, 512, 128)
    timers = {
        "variance, Tensor.var": lambda: _variance_var(x),
        "variance, mean squared centred batch": lambda: _variance_centred(x),
        "variance, Tensor.var, vmap over 2": lambda: torch.vmap(_variance_var)(pair),
        "variance, mean squared centred batch, vmap over 2": lambda: torch.vmap(_variance_centred)(pair),
        "training forward + backward, torchrl BatchRenorm1d": lambda s=_norm_step(BatchRenorm1d(128)): s(x),
        "training forward + backward, CappedBatchRenorm1d": lambda s=_norm_step(CappedBatchRenorm1d(128)): s(x),
    }
    times = {name: [] for name in timers}
    for fn in timers.values():  # warm-up
        fn()
    for _ in range(repeats):  # interleaved, so that load changes hit every variant alike
        for name, fn in timers.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return [{"variant": k, "ms": round(statistics.median(v) * 1e3, 4)} for k, v in times.items()]


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    table = rows(args.repeats)
    by_name = {r["variant"]: r["ms"] for r in table}
    pairs = [
        ("variance, Tensor.var", "variance, mean squared centred batch"),
        ("variance, Tensor.var, vmap over 2", "variance, mean squared centred batch, vmap over 2"),
        ("training forward + backward, torchrl BatchRenorm1d", "training forward + backward, CappedBatchRenorm1d"),
    ]
    lines = [
        "# Batch variance in CrossQ's critic",
        "",
        f"Hardware: {cpu_model()}, {os.cpu_count()} cores, torch {torch.__version__}, 1 thread. "
        f"Date: {time.strftime('%Y-%m-%d %H:%M:%S')}. Load average at the end {list(os.getloadavg())}. "
        f"A (512, 128) batch, medians of {args.repeats} interleaved calls.",
        "",
        "| variant | ms | speed-up of the second of its pair |",
        "|---|---:|---:|",
    ]
    for slow, fast in pairs:
        lines.append(f"| {slow} | {by_name[slow]:.4f} | |")
        lines.append(f"| {fast} | {by_name[fast]:.4f} | {by_name[slow] / by_name[fast]:.2f}× |")
    md = "\n".join(lines) + "\n"
    print(md)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_batch_renorm.md").write_text(md)
    return table


if __name__ == "__main__":
    main()
