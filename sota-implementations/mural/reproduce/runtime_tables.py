"""Table 1 and Table 2 of the appendix: seconds per input and per RL epoch, feed-forward vs meta-NML vs naive CNML.

    python sota-implementations/mural/reproduce/runtime_tables.py            # about 40 min on 2 cores (12 envs)
    python sota-implementations/mural/reproduce/runtime_tables.py --fast --out /tmp/rt

Measured side by side in one run, on every env of ``conf/env`` (``--envs`` picks some):

* **Table 1** (seconds per input): ``benchmarks/bench_meta_nml.py``'s per-input measurement for each classifier
  input size d of those envs at the CPU size (512, 512), and for d = 2 also at the paper's (2048, 2048):
  feed-forward (the unadapted network), meta-NML (batched, fast one-step path) and naive CNML (200 Adam steps
  per label, EXTRAPOLATED from a few steps, as the paper did).
* **Table 2** (seconds per RL epoch of 1000 env steps): real epochs of the training script with the cpu preset,
  for VICE (feed-forward MLE classifier) and MURAL with the reward computed once per collected state (the
  paper's setting) and relabelled with the current classifier (our default ``refresh``: new states at collection,
  the whole buffer after each meta-NML update), each with the (512, 512) meta-NML; the naive
  CNML epoch is EXTRAPOLATED as the VICE epoch plus 1000 naive per-input costs (one label per collected state).
  Epochs after the first are averaged (the first holds the random warm-up and the initial meta-training). The
  naive CNML per-input cost is the (512, 512) one of the env's classifier input size.

Writes ``runtime_tables.md`` and ``runtime_tables.csv`` under ``--out`` (default ``docs/results/reproduce``).
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from torchrl_mural import benchmarking
from torchrl_mural.training import read_metrics

REPO = Path(__file__).resolve().parents[3]

ENVS = sorted(p.stem for p in (REPO / "conf" / "env").glob("*.yaml"))


def classifier_dims(envs: list[str]) -> dict[str, int]:
    """The classifier input size d of each env (composed with Hydra, one env built per name)."""
    from hydra import compose, initialize_config_dir

    from torchrl_mural import builders

    dims = {}
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base=None):
        for name in envs:
            cfg = compose("config", overrides=[f"env={name}"])
            env = builders.make_env(cfg, batch_size=1, seed=0)
            dims[name] = builders.classifier_in_features(cfg, env)
            env.close()
    return dims


def rl_epoch_seconds(overrides: list[str], frames: int, workdir: Path) -> float:
    run_dir = workdir / "_".join(o.replace("/", "-").replace("=", "-") for o in overrides)
    args = [
        sys.executable,
        str(REPO / "sota-implementations" / "mural" / "mural.py"),
        *overrides,
        f"collector.total_frames={frames}",
        "logger=none",
        "num_threads=1",
        "eval.pictures=false",
        "checkpoint.every_epochs=1000",
        f"hydra.run.dir={run_dir}",
    ]
    env = dict(os.environ, MUJOCO_GL="disable")
    subprocess.run(args, check=True, capture_output=True, text=True, env=env)
    rows = read_metrics(run_dir)
    per_epoch = [sum(v for k, v in r.items() if k.startswith("time/") and k != "time/fps") for r in rows[1:]]
    return sum(per_epoch) / len(per_epoch)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="smoke-sized epochs and one env (a test)")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "results" / "reproduce")
    parser.add_argument("--envs", nargs="+", default=None, help=f"env names (default: all of {ENVS})")
    parser.add_argument("--frames", type=int, default=4000, help="env steps per Table 2 measurement")
    args = parser.parse_args(argv)
    torch.set_flush_denormal(True)
    start = time.perf_counter()
    envs = args.envs or (["zigzag_maze"] if args.fast else ENVS)
    unknown = sorted(set(envs) - set(ENVS))
    if unknown:
        raise ValueError(f"--envs: unknown env(s) {unknown}; available: {ENVS}.")
    dims = classifier_dims(envs)
    base = (32, 32) if args.fast else (512, 512)
    sizes = [(d, base) for d in sorted(set(dims.values()))] + ([] if args.fast else [(2, (2048, 2048))])
    per_input = {}
    for d, hidden in sizes:
        rows = benchmarking.per_input_rows(d, hidden, quick=True)
        per_input[(d, hidden)] = next(r for r in rows if r["batch"] == 1000)
    preset = "preset=smoke" if args.fast else "preset=cpu"
    frames = 800 if args.fast else args.frames
    epoch_frames = 200 if args.fast else 1000
    table2 = []
    with tempfile.TemporaryDirectory() as tmp:
        for env_name in envs:
            row = {"env": env_name, "d": dims[env_name]}
            row["vice"] = rl_epoch_seconds([f"env={env_name}", "baseline=vice", preset], frames, Path(tmp))
            row["mural_collection_time"] = rl_epoch_seconds(
                [f"env={env_name}", "baseline=mural", "baseline.reward_placement=collector", preset], frames, Path(tmp)
            )
            row["mural_relabelled"] = rl_epoch_seconds(
                [f"env={env_name}", "baseline=mural", "baseline.reward_placement=refresh", preset], frames, Path(tmp)
            )
            naive = per_input[(dims[env_name], base)]["naive_cnml_extrapolated"]
            row["naive_cnml_extrapolated"] = row["vice"] + epoch_frames * naive
            table2.append(row)
    meta = {
        "hardware": f"{benchmarking.cpu_model()}, {os.cpu_count()} cores, torch {torch.__version__}",
        "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "load_average_end": os.getloadavg(),
        "seconds": round(time.perf_counter() - start, 1),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Table 1 and Table 2 on CPU",
        "",
        f"Hardware: {meta['hardware']}; {meta['date']}; load average at the end "
        f"{[round(x, 2) for x in meta['load_average_end']]}; whole run {meta['seconds']} s.",
        "",
        "## Table 1: seconds per input (batches of 1000 queries)",
        "",
        "| d | hidden | feed-forward | meta-NML | naive CNML (extrapolated) | meta-NML / FF | naive / meta-NML |",
        "|---:|---|---:|---:|---:|---:|---:|",
    ]
    for (d, hidden), r in per_input.items():
        lines.append(
            f"| {d} | {hidden} | {r['feedforward']:.2e} | {r['meta_fast_shared']:.2e} | "
            f"{r['naive_cnml_extrapolated']:.2e} "
            f"| {r['ratio_shared_to_ff']:.1f}x | {r['naive_cnml_extrapolated'] / r['meta_fast_shared']:.0f}x |"
        )
    lines += [
        "",
        f"## Table 2: seconds per RL epoch ({epoch_frames} env steps, {preset})",
        "",
        "| env | d | VICE (feed-forward) | MURAL, reward at collection | MURAL, relabelled (refresh) "
        "| naive CNML (extrapolated) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in table2:
        lines.append(
            f"| {r['env']} | {r['d']} | {r['vice']:.2f} | {r['mural_collection_time']:.2f} | "
            f"{r['mural_relabelled']:.2f} "
            f"| {r['naive_cnml_extrapolated']:.0f} |"
        )
    (args.out / "runtime_tables.md").write_text("\n".join(lines) + "\n")
    with open(args.out / "runtime_tables.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(table2[0]))
        writer.writeheader()
        writer.writerows(table2)
    print("\n".join(lines))
    return {"per_input": {f"d={d} {hidden}": r for (d, hidden), r in per_input.items()}, "table2": table2, "meta": meta}


if __name__ == "__main__":
    main()
