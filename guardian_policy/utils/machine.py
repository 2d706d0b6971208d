"""What decides the last bits of a flight: the CPU and the kernels its libraries dispatch to.

A closed-loop flight is chaotic, so a figure stored from flights repeats exactly only where
the same kernels ran: the same CPU model, the same library versions, thread counts and
dispatch settings. :func:`kernel_fingerprint` records them beside stored figures (the
evaluation CLI's output, a shipped policy's ``training_summary.json``), so that a reader can
tell whether a re-flown figure should repeat bit for bit or only in distribution
(:func:`guardian_policy.utils.stats.agreement_with_stored`).
"""

from __future__ import annotations

import os
import platform
from typing import Any

KERNEL_ENV_VARS = (
    "ATEN_CPU_CAPABILITY",        # ATen's vectorized kernels (default / avx2 / avx512)
    "ONEDNN_MAX_CPU_ISA",         # oneDNN convolutions
    "MKL_CBWR",                   # MKL's GEMM code path (torch's dense layers)
    "MKL_ENABLE_INSTRUCTIONS",
    "NPY_DISABLE_CPU_FEATURES",   # numpy's SIMD ufunc loops
    "OPENBLAS_CORETYPE",          # numpy's and scipy's BLAS
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
)
"""Environment variables that change which kernels run (read when the libraries load)."""


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``'s, else :func:`platform.processor`)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def kernel_fingerprint() -> dict[str, Any]:
    """``cpu``, ``cpu_capability`` (the kernel set ATen dispatches to), ``torch_threads``,
    ``versions`` of the numerical libraries and the :data:`KERNEL_ENV_VARS` that are set."""
    # package versions are read only when the fingerprint is asked for
    from importlib.metadata import PackageNotFoundError, version

    # torch loads only when the fingerprint is asked for
    import torch

    versions = {}
    for name in ("torch", "numpy", "scipy", "jsbsim", "embreex", "rotorpy"):
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    return {"cpu": cpu_model(), "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "torch_threads": torch.get_num_threads(), "versions": versions,
            "kernel_env": {k: os.environ[k] for k in KERNEL_ENV_VARS if k in os.environ}}
