"""The machine a benchmark ran on, and its process's memory: plain data for bench.json."""

from __future__ import annotations

import os
import platform
import resource
import sys
from typing import Any

import jax
import numpy as np

from jaxchair.bench._peers import peer_versions


def enable_x64() -> None:
    """float64 runs need `jax_enable_x64`; switched on once, before anything is traced."""
    if not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)


def machine_info() -> dict[str, Any]:
    """Platform, CPU, cores, versions, XLA flags and JAX devices, as plain data."""
    import jaxlib
    import scipy

    devices = jax.local_devices()
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        affinity = None
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "python": sys.version.split()[0],
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": affinity,
        "load_average_1_5_15": load_average(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        **peer_versions(),
        "XLA_FLAGS": os.environ.get("XLA_FLAGS"),
        "jax_devices": f"{len(devices)} x {devices[0].platform}",
        "jax_compilation_cache_dir": jax.config.jax_compilation_cache_dir,
    }


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (None where the OS has none)."""
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def peak_rss_mib() -> float:
    """The process's peak resident set size so far (ru_maxrss), MiB."""
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kib / (1024 * 1024) if sys.platform == "darwin" else kib / 1024


def _cpu_model() -> str | None:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None
