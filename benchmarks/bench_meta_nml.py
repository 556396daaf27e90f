"""Benchmark of meta-NML on CPU: a table like the appendix's Table 1 (seconds per input) and Table 2 (per epoch).

Measured side by side in one run, on the same networks and data:

* feed-forward: ``MetaNML.p_mle`` (the unadapted network, same input checks);
* meta-NML, batched ``torch.func`` (``vmap(grad)`` over (query, label) tasks, the reference path);
* meta-NML, fast exact low-rank path, with the adaptation minibatch shared by the queries of a call (default)
  and fresh per query (the authors' estimator);
* naive CNML (:class:`~torchrl_mural.nml.NaiveCNML`, 200 Adam steps per label on the 2048-point pool, as in
  ``cpu-perf.md`` §3), EXTRAPOLATED linearly from a few steps on one query;
* seconds per meta-training epoch: 128 query points x both labels = 256 tasks = 16 Adam updates of 16 tasks;
* the error of the cheap outer loss (64 points, kernel-sampled or uniform) against the authors' 2047 points.

Run ``python benchmarks/bench_meta_nml.py`` (about 10 minutes) or ``--quick`` (1-2 minutes). Results go to
``benchmarks/results/bench_meta_nml[_quick].{md,json}`` with the hardware named. Rows whose cost is extrapolated
say so. Timings are medians over repeats; other processes on a shared machine inflate them, so compare the ratios
measured in the same run.
"""

from __future__ import annotations

import torch

# Before the first parallel op: OpenMP workers inherit the FP control word when they are created. Clustered data
# makes kernel products underflow into float32 denormals, which slows CPU meta-training 2.5-3x without this.
torch.set_flush_denormal(True)

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from torchrl_mural.benchmarking import NAIVE_STEPS, clustered_data, cpu_model, per_input_rows  # noqa: E402
from torchrl_mural.nml.meta_batch import MetaBatchSampler  # noqa: E402
from torchrl_mural.nml import MetaNML  # noqa: E402
from torchrl_mural.nml.meta_nml import EARLIER_DEFAULTS  # noqa: E402
from torchrl_mural.objectives import MetaNMLLoss  # noqa: E402


def epoch_rows(hidden: tuple[int, int], quick: bool) -> list[dict]:
    """Seconds per meta-training epoch: 16 Adam steps x 16 tasks (128 points x both labels)."""
    torch.manual_seed(0)
    pos, neg = clustered_data(2)
    rows = []
    variants = [
        ("2nd order, outer 64 kernel-sampled", {}),
        ("1st order, outer 64 kernel-sampled", {"first_order": True}),
    ]
    variants.append(("2nd order, authors' outer 2047 uniform", {"outer_batch_size": None, "outer_sampling": "uniform"}))
    for name, kw in variants:
        model = MetaNML(2, **{**EARLIER_DEFAULTS, "hidden_sizes": hidden, **kw})
        authors = "outer_batch_size" in kw
        steps = 16 if not (quick or (authors and hidden[0] > 512)) else (2 if authors else 4)
        model.fit(pos, neg, num_steps=1)  # warm-up (allocations, first Adam step)
        t = time.perf_counter()
        model.fit(pos, neg, num_steps=steps)
        sec = (time.perf_counter() - t) * 16 / steps
        rows.append(
            {
                "hidden": list(hidden),
                "variant": name,
                "seconds_per_epoch": sec,
                "adam_steps_measured": steps,
                "extrapolated": steps != 16,
            }
        )
    return rows


def outer_error_rows(quick: bool) -> list[dict]:
    """Error of the cheap outer losses against the authors' 2047-point outer loss, on the same tasks."""
    torch.manual_seed(0)
    pos, neg = clustered_data(2)
    model = MetaNML(2, **{**EARLIER_DEFAULTS, "hidden_sizes": (256, 256)}, first_order=False)
    model.fit(pos, neg, num_steps=20)  # a partly meta-trained network
    loss = MetaNMLLoss(model.network, inner_lr=model.inner_lr)
    ref_sampler = MetaBatchSampler(pos, neg, outer_batch_size=None, outer_sampling="uniform")
    td = ref_sampler.sample(8 if quick else 32)  # 16 / 64 tasks

    def meta_grad(batch):
        model.network.zero_grad()
        out = loss(batch)["loss_meta_nml"]
        out.backward()
        return out.detach(), torch.cat([p.grad.reshape(-1) for p in model.network.parameters()])

    ref_loss, ref_grad = meta_grad(td)
    rows = []
    draws = 3 if quick else 10
    for sampling in ("kernel", "uniform"):
        for n in (16, 64, 256):
            est = MetaBatchSampler(pos, neg, outer_batch_size=n, outer_sampling=sampling)
            est.pool_inputs, est.pool_labels = ref_sampler.pool_inputs, ref_sampler.pool_labels
            loss_err, grad_err = [], []
            for _ in range(draws):
                other = est.sample_tasks(td["query"][:, 0])
                batch = td.clone()
                for key in ("outer_input", "outer_label", "outer_weight"):
                    batch.set(key, other[key])  # same tasks and adaptation sets, another outer set
                lo, g = meta_grad(batch)
                loss_err.append(((lo - ref_loss).abs() / ref_loss).item())
                grad_err.append(((g - ref_grad).norm() / ref_grad.norm()).item())
            rows.append(
                {
                    "outer_sampling": sampling,
                    "outer_points": n,
                    "tasks": td.numel(),
                    "mean_rel_loss_error": statistics.mean(loss_err),
                    "mean_rel_grad_error": statistics.mean(grad_err),
                }
            )
    return rows


def to_markdown(meta: dict, per_input: list[dict], epochs: list[dict], outer: list[dict]) -> str:
    lines = [
        f"# meta-NML CPU benchmark{' (--quick)' if meta['quick'] else ''}",
        "",
        f"Hardware: {meta['cpu']}, {meta['cores']} cores, torch {meta['torch']} ({meta['threads']} threads), "
        f"flush-denormal on. Date: {meta['date']}. Load average (1, 5, 15 min) at start "
        f"{meta['loadavg_start']}, at end {meta['loadavg_end']} (other processes share the cores).",
        "",
        "## Seconds per input (Table 1 layout)",
        "",
        "| d | hidden | batch | feed-forward | meta-NML fast (shared mb) | ratio | meta-NML fast (per-query mb) | "
        "meta-NML torch.func | naive CNML (extrap.) | naive / meta fast |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in per_input:
        lines.append(
            f"| {r['d']} | {tuple(r['hidden'])} | {r['batch']} | {r['feedforward']:.2e} | "
            f"{r['meta_fast_shared']:.2e} | "
            f"{r['ratio_shared_to_ff']:.1f}x | {r['meta_fast_per_query']:.2e} | {r['meta_func']:.2e} | "
            f"{r['naive_cnml_extrapolated']:.2e} | {r['naive_cnml_extrapolated'] / r['meta_fast_shared']:.0f}x |"
        )
    lines += [
        "",
        "The ratio is the median of paired, back-to-back ratios. The fast path gathers rows of the context "
        "statistics (a forward and unit backward over the 2048-point pool), computed once per parameter update: "
        + ", ".join(
            f"{tuple(r['hidden'])}, d={r['d']}: {r['context_prepare_once']:.3f} s" for r in per_input if r["batch"] == 1
        )
        + ".",
    ]
    lines += [
        "",
        "torch.func is measured on a few queries per call (linear in queries). Naive CNML is measured with "
        f"{per_input[0]['naive_steps_measured']} Adam steps on one query (both labels, 2048-point pool) and "
        f"extrapolated linearly to {NAIVE_STEPS} steps.",
        "",
        "## Seconds per meta-training epoch (128 points x 2 labels = 256 tasks = 16 Adam steps)",
        "",
        "| hidden | variant | s / epoch | Adam steps measured |",
        "|---|---|---:|---:|",
    ]
    for r in epochs:
        lines.append(
            f"| {tuple(r['hidden'])} | {r['variant']} | {r['seconds_per_epoch']:.2f}"
            f"{' (extrap.)' if r['extrapolated'] else ''} | {r['adam_steps_measured']} |"
        )
    lines += [
        "",
        "## Cheap outer loss vs the authors' 2047-point outer loss (same tasks, (256, 256), d=2, clustered)",
        "",
        "| outer sampling | points | tasks | mean rel. loss error | mean rel. meta-gradient error |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in outer:
        lines.append(
            f"| {r['outer_sampling']} | {r['outer_points']} | {r['tasks']} | {r['mean_rel_loss_error']:.3f} | "
            f"{r['mean_rel_grad_error']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a 1-2 minute run: d in {2, 15}, fewer repeats")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args()
    meta = {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "quick": args.quick,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "loadavg_start": list(os.getloadavg()),
    }
    dims = (2, 15) if args.quick else (2, 4, 5, 7, 15)
    per_input = []
    for hidden in ((512, 512), (2048, 2048)):
        for d in dims:
            per_input += per_input_rows(d, hidden, args.quick)
            print(per_input[-1], flush=True)
    epochs = epoch_rows((512, 512), args.quick) + epoch_rows((2048, 2048), args.quick)
    outer = outer_error_rows(args.quick)
    meta["loadavg_end"] = list(os.getloadavg())
    md = to_markdown(meta, per_input, epochs, outer)
    print(md)
    args.out.mkdir(parents=True, exist_ok=True)
    stem = "bench_meta_nml_quick" if args.quick else "bench_meta_nml"
    (args.out / f"{stem}.md").write_text(md)
    (args.out / f"{stem}.json").write_text(
        json.dumps({"hardware": meta, "per_input": per_input, "epochs": epochs, "outer_error": outer}, indent=1)
    )


if __name__ == "__main__":
    main()
