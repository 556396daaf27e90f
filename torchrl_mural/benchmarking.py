"""What the benchmarks and the reproduce scripts share: the hardware they name in their results, paired timers, and
meta-NML's seconds per input (the appendix's Table 1, ``benchmarks/bench_meta_nml.py`` and
``reproduce/runtime_tables.py``).

Examples:
    >>> from torchrl_mural.benchmarking import cpu_model, paired
    >>> isinstance(cpu_model(), str)
    True
    >>> a, b = paired(lambda: sum(range(100)), lambda: sum(range(1000)), inner=2)
    >>> a >= 0 and b >= 0
    True
"""

from __future__ import annotations

import platform
import statistics
import time
from pathlib import Path

import torch

from torchrl_mural.nml import MetaNML, NaiveCNML
from torchrl_mural.nml.meta_nml import EARLIER_DEFAULTS


def cpu_model() -> str:
    """``model name`` from /proc/cpuinfo, else what :func:`platform.processor` says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def kernel_isa() -> str:
    """The instruction set of torch's own (ATen) CPU kernels: ``AVX2``, ``AVX512``, ...

    Detected from the CPU, or what ``ATEN_CPU_CAPABILITY`` (read once, when the process starts using torch) overrides
    it to. Float32 results differ in the last bits between these kernels, and SAC amplifies that, so a run replays row
    for row only under the same value. Measured on AMD EPYC: ``ATEN_CPU_CAPABILITY=avx2`` on an AVX-512 host replays
    an AVX2-only host's rows exactly. It does not steer MKL's matrix multiplies, which pick their own code path
    (``MKL_ENABLE_INSTRUCTIONS``); on Intel hosts that may matter too (not measured).
    """
    return torch.backends.cpu.get_cpu_capability()


NAIVE_STEPS = 200  # Adam steps per label of naive CNML (cpu-perf.md §3)


def timeit(fn, repeats: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def paired(fn_a, fn_b, inner: int = 3) -> tuple[float, float]:
    """Best-of-``inner`` time of ``fn_a`` and of ``fn_b``, measured back to back."""
    fn_a(), fn_b()
    ta, tb = [], []
    for _ in range(inner):
        t = time.perf_counter()
        fn_a()
        ta.append(time.perf_counter() - t)
        t = time.perf_counter()
        fn_b()
        tb.append(time.perf_counter() - t)
    return min(ta), min(tb)


def clustered_data(d: int, n_pos: int = 150, n_neg: int = 4000) -> tuple[torch.Tensor, torch.Tensor]:
    """Early-RL-like data: visited states around the start, goal examples tight around the goal."""
    start, goal = torch.full((d,), -1.0), torch.full((d,), 1.0)
    return goal + 0.05 * torch.randn(n_pos, d), start + 0.4 * torch.randn(n_neg, d)


def per_input_rows(d: int, hidden: tuple[int, int], quick: bool) -> list[dict]:
    torch.manual_seed(0)
    pos, neg = clustered_data(d)
    model = MetaNML(d, **{**EARLIER_DEFAULTS, "hidden_sizes": hidden})
    model.set_context(pos, neg)  # the 1024 + 1024 balanced pool
    rows = []
    reps = 3 if quick else 7
    for batch in (1, 1000):
        x = neg[:batch] + 0.1 * torch.randn(batch, d)
        row = {"d": d, "hidden": list(hidden), "batch": batch}
        model.adaptation_mode = "shared"
        # Paired, interleaved repeats: on a shared machine the load drifts, the ratio of neighbours is robust.
        pairs = [paired(lambda: model.p_mle(x), lambda: model.p_success(x)) for _ in range(reps * 2)]
        row["feedforward"] = statistics.median(p[0] for p in pairs) / batch
        row["meta_fast_shared"] = statistics.median(p[1] for p in pairs) / batch
        row["ratio_shared_to_ff"] = statistics.median(p[1] / p[0] for p in pairs)
        model.adaptation_mode = "per_query"
        row["meta_fast_per_query"] = timeit(lambda: model.p_success(x), reps) / batch
        # torch.func reference: measured on at most a few queries (cost is linear in queries), per input.
        nf = min(batch, 4 if quick else 16)
        model.adaptation_mode = "shared"
        row["meta_func_queries_measured"] = nf
        row["meta_func"] = timeit(lambda: model.nml_log_probs(x[:nf], method="func"), 1 if quick else 3) / nf
        rows.append(row)
    # The context statistics (forward + unit backward over the 2048-point pool), once per parameter update.
    prep = timeit(lambda: (model.__setattr__("_stats_cache", None), model.p_success(x[:1])), reps)
    for row in rows:
        row["context_prepare_once"] = prep
    # Naive CNML: 2 tasks (one query, both labels) for a few Adam steps, extrapolated to NAIVE_STEPS.
    steps = 2 if quick else 5
    naive = NaiveCNML(model.network, d, steps_per_query=steps, lr=1e-3, optimizer="adam", tol=0.0)
    naive.fit(model.context_inputs[model.context_labels == 1], model.context_inputs[model.context_labels == 0])
    per_query = timeit(lambda: naive.p_success(x[:1]), 1 if quick else 2) * NAIVE_STEPS / steps
    for row in rows:
        row["naive_cnml_extrapolated"] = per_query
        row["naive_steps_measured"] = steps
    return rows
