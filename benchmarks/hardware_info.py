"""The CPU model name and the kernels torch dispatches to, shared by the scripts that name their hardware."""

from __future__ import annotations

import platform
from pathlib import Path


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
    import torch

    return torch.backends.cpu.get_cpu_capability()
