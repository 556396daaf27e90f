"""bf16 autocast on CPU: meta-NML labelling and the SAC step in float32 against
``torch.autocast("cpu", dtype=torch.bfloat16)``, side by side in one run, at hidden sizes (512, 512) and
(2048, 2048) (issue 14).

For each size the script times (medians of interleaved repeats, 1 thread):

* meta-NML labelling: ``MetaNML.p_success`` on 256 maze states (the cpu preset's classifier with that hidden
  size, a short fit on synthetic visited / goal data) in float32 and on a bf16 copy of the model (the fast path's
  in-place float32 updates do not run under autocast), and |p_bf16 - p_fp32| over those states under the same
  seed (each call draws its adaptation minibatch; adoption needs <= 0.01), next to the float32 call-to-call noise
  (two seeds);
* the SAC step: the training script's ``SACUpdater`` (``SACLoss`` + Adam + ``SoftUpdate``, batch 256) with that
  hidden size for actor and critics, the loss computed under autocast.

bf16 pays off only where the CPU multiplies bf16 natively (AMX-BF16 or AVX512-BF16); elsewhere autocast adds casts
and emulated matmuls. The script names the CPU flags it found.

    python benchmarks/bench_bf16.py            # both sizes (~5 min on 2 vCPUs)
    python benchmarks/bench_bf16.py --quick    # (64, 64) only, few repeats (a test, not a result)

Results: ``benchmarks/results/bench_bf16[_quick].{md,json}``; the last line printed is one JSON object.
"""

from __future__ import annotations

import torch

torch.set_flush_denormal(True)  # as the training script

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from contextlib import nullcontext  # noqa: E402
from pathlib import Path  # noqa: E402

from torchrl_mural.benchmarking import cpu_model  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
from torchrl_mural import builders  # noqa: E402

from hydra import compose, initialize_config_dir  # noqa: E402

from torchrl_mural.training import SACUpdater  # noqa: E402


def bf16_flags() -> list[str]:
    """The CPU flags that make bf16 matmuls native (empty: emulated)."""
    try:
        flags = next(line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("flags"))
    except (OSError, StopIteration):
        return []
    return sorted({f for f in flags.split() if f in {"amx_bf16", "avx512_bf16"}})


def autocast(enabled: bool):
    return torch.autocast("cpu", dtype=torch.bfloat16) if enabled else nullcontext()


def interleaved(fns: dict, repeats: int) -> dict[str, float]:
    """Median seconds per call of each function, calls interleaved so that load changes hit them alike."""
    for fn in fns.values():
        fn()
    times = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(v) for name, v in times.items()}


def config(hidden: tuple[int, ...]):
    """The cpu preset with ``hidden`` for meta-NML and for SAC's actor and critics."""
    sizes = f"[{','.join(map(str, hidden))}]"
    # The shared adaptation draw, as when the committed results were measured (the preset's "auto" is the kernel draw).
    overrides = [
        "preset=cpu",
        "baseline=mural",
        f"network.hidden_sizes={sizes}",
        f"classifier.hidden_sizes={sizes}",
        "classifier.adaptation_mode=shared",
        "optim.loss=sac",  # TorchRL's SACLoss and a fresh adaptation draw per call (the noise column), as when the
        "classifier.query_draw=resample",  # committed results were measured
    ]
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return builders.resolve_config(compose("config", overrides=overrides))


def meta_nml_row(hidden: tuple[int, ...], repeats: int, fit_steps: int) -> dict:
    cfg = config(hidden)
    env = builders.make_env(cfg, batch_size=1, seed=0, task=builders.make_task(cfg))
    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    visited = torch.rand(4096, 2, generator=gen) * torch.tensor([3.0, 8.0]) + torch.tensor([-4.0, -4.0])
    goal = torch.tensor([3.0, 3.0]) + 0.05 * torch.randn(150, 2, generator=gen)
    model = builders.make_classifier(cfg, env).fit(goal, visited, num_steps=fit_steps)
    queries = (torch.rand(256, 2, generator=gen) * 2 - 1) * 4
    # The fast low-rank path updates float32 buffers in place (addmm_), which autocast cannot retype, so bf16 is
    # measured on a bf16 copy of the whole model (weights, pool and queries in bf16): the most autocast could give.
    # Each call draws its adaptation minibatch from the global RNG: the same seed before each call, so that the
    # difference is the precision's; fp32 against fp32 under two seeds is the call-to-call noise for scale.
    low_model = copy.deepcopy(model).to(torch.bfloat16)
    with torch.no_grad():
        torch.manual_seed(1)
        ref = model.p_success(queries)
        torch.manual_seed(1)
        low = low_model.p_success(queries.to(torch.bfloat16)).float()
        torch.manual_seed(2)
        other_draw = model.p_success(queries)

    def label(bf16: bool):
        def call():
            with torch.no_grad():
                (low_model.p_success(queries.to(torch.bfloat16)) if bf16 else model.p_success(queries))

        return call

    t = interleaved({"fp32": label(False), "bf16": label(True)}, repeats)
    return {
        "part": "meta-NML labelling (256 states)",
        "hidden": list(hidden),
        "fp32_ms": t["fp32"] * 1e3,
        "bf16_ms": t["bf16"] * 1e3,
        "speedup": t["fp32"] / t["bf16"],
        "max_abs_dp": float((low - ref).abs().max()),
        "mean_abs_dp": float((low - ref).abs().mean()),
        "fp32_noise_max": float((other_draw - ref).abs().max()),
        "fp32_noise_mean": float((other_draw - ref).abs().mean()),
    }


class _AutocastLoss(torch.nn.Module):
    """A loss module's forward under bf16 autocast (parameters, gradients and Adam stay float32)."""

    def __init__(self, loss):
        super().__init__()
        self.loss = loss

    def forward(self, td):
        with autocast(True):
            return self.loss(td)


def sac_row(hidden: tuple[int, ...], repeats: int) -> dict:
    cfg = config(hidden)
    env = builders.make_env(cfg, batch_size=10, seed=0, task=builders.make_task(cfg))
    rb = builders.make_replay_buffer(cfg)
    rb.extend(env.rollout(300, break_when_any_done=False).reshape(-1))

    def updater(bf16: bool) -> SACUpdater:
        torch.manual_seed(0)
        actor, qvalue = builders.make_sac_agent(cfg, env)
        loss, target = builders.make_loss(cfg, actor, qvalue)
        optimizer = builders.make_optimizer(cfg, loss)
        return SACUpdater(_AutocastLoss(loss) if bf16 else loss, optimizer, target)

    fp32, bf16 = updater(False), updater(True)
    t = interleaved({"fp32": lambda: fp32.update(rb, 1), "bf16": lambda: bf16.update(rb, 1)}, repeats)
    return {
        "part": "SAC step (batch 256)",
        "hidden": list(hidden),
        "fp32_ms": t["fp32"] * 1e3,
        "bf16_ms": t["bf16"] * 1e3,
        "speedup": t["fp32"] / t["bf16"],
        "max_abs_dp": None,
        "mean_abs_dp": None,
        "fp32_noise_max": None,
        "fp32_noise_mean": None,
    }


def to_markdown(meta: dict, rows: list[dict]) -> str:
    lines = [
        f"# bf16 autocast on CPU{' (--quick)' if meta['quick'] else ''}",
        "",
        f"Hardware: {meta['cpu']}, {meta['cores']} cores, bf16 flags: {meta['bf16_flags'] or 'none'}, torch "
        f"{meta['torch']}, 1 thread. Date: {meta['date']}. Load average at start {meta['loadavg_start']}.",
        "",
        "| part | hidden | fp32 ms | bf16 ms | speedup | abs dp bf16 vs fp32, max / mean (same seed) | "
        "fp32 call-to-call noise, max / mean |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        dp = noise = ""
        if r["max_abs_dp"] is not None:
            dp = f"{r['max_abs_dp']:.4f} / {r['mean_abs_dp']:.4f}"
            noise = f"{r['fp32_noise_max']:.4f} / {r['fp32_noise_mean']:.4f}"
        lines.append(
            f"| {r['part']} | {tuple(r['hidden'])} | {r['fp32_ms']:.2f} | {r['bf16_ms']:.2f} | "
            f"{r['speedup']:.2f} | {dp} | {noise} |"
        )
    adopt = [r for r in rows if r["speedup"] > 1.0 and (r["max_abs_dp"] is None or r["max_abs_dp"] <= 0.01)]
    lines += [
        "",
        "Adoption rule: faster and |dp| <= 0.01. "
        + (
            "Meets it: " + ", ".join(f"{r['part']} {tuple(r['hidden'])}" for r in adopt)
            if adopt
            else "No row meets it: float32 stays the default."
        ),
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="(64, 64) only, few repeats")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    sizes = [(64, 64)] if args.quick else [(512, 512), (2048, 2048)]
    repeats = 3 if args.quick else 20
    meta = {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "bf16_flags": bf16_flags(),
        "torch": torch.__version__,
        "quick": args.quick,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "loadavg_start": list(os.getloadavg()),
    }
    rows = []
    for hidden in sizes:
        rows.append(meta_nml_row(hidden, repeats, fit_steps=2 if args.quick else 16))
        rows.append(sac_row(hidden, repeats))
        print(rows[-2], rows[-1], sep="\n", flush=True)
    md = to_markdown(meta, rows)
    print(md)
    args.out.mkdir(parents=True, exist_ok=True)
    stem = "bench_bf16_quick" if args.quick else "bench_bf16"
    (args.out / f"{stem}.md").write_text(md)
    result = {"hardware": meta, "rows": rows}
    (args.out / f"{stem}.json").write_text(json.dumps(result, indent=1))
    print(
        json.dumps(
            {
                "speedups": {f"{r['part']} {tuple(r['hidden'])}": round(r["speedup"], 3) for r in rows},
                "max_abs_dp": {str(tuple(r["hidden"])): r["max_abs_dp"] for r in rows if r["max_abs_dp"] is not None},
            }
        )
    )
    return result


if __name__ == "__main__":
    main()
