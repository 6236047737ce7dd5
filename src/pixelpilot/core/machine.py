"""What machine a figure was measured on: the facts that decide whether two runs can agree bit for bit.

Training is bit-identical on the same machine with the same torch threads (docs: "Determinism").
Across CPUs it is not: torch and oneDNN pick their kernels by the instruction set the CPU offers
(``torch.backends.cpu.get_cpu_capability()``: AVX2, AVX512, ...), and kernels of another width sum in
another order. So a figure records the CPU model, the instruction-set flags that select kernels and
torch's own pick, beside the versions.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np
import torch

# the /proc/cpuinfo flags that change which vector kernels torch, oneDNN and numpy run
KERNEL_FLAGS = ("sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512bw", "avx512vl", "avx512_vnni",
                "avx512_bf16", "amx_tile", "asimd", "sve")


def _cpuinfo(text: str) -> tuple[str, list[str]]:
    """(CPU model name, the kernel-selecting flags present) from /proc/cpuinfo's text. Pure."""
    model, flags = "", set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key in ("model name", "Model", "cpu model") and not model:
            model = value.strip()
        elif key in ("flags", "Features") and not flags:
            flags = set(value.split())
    return model, [f for f in KERNEL_FLAGS if f in flags]


def machine_facts() -> dict:
    """CPU model, cores this process may use, kernel flags, torch's CPU capability and the versions."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        text = ""
    model, flags = _cpuinfo(text)
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    return {"cpu": model or platform.processor() or platform.machine(), "arch": platform.machine(),
            "cores": cores, "cpu_flags": flags, "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__}


def describe(facts: dict | None = None) -> str:
    """One line: ``AMD EPYC (x86_64), 2 cores, kernels AVX2 (avx avx2 fma ...), Python 3.11.7, torch 2.14.1``."""
    f = facts or machine_facts()
    return (f"{f['cpu']} ({f['arch']}), {f['cores']} cores, torch kernels {f['torch_cpu_capability']} "
            f"(flags: {' '.join(f['cpu_flags']) or 'none listed'}), Python {f['python']}, torch {f['torch']}, "
            f"numpy {f['numpy']}")
