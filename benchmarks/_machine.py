"""The one line every benchmark prints about the machine it ran on (these machines are shared
and noisy, so a figure is read with its load). Imported by the benchmarks from their own folder.
"""

from __future__ import annotations

import os
import platform


def usable_cpus() -> int:
    """The CPUs this process may run on (``taskset`` narrows them), or all of them."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo``), or what :mod:`platform` knows."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine(*extra: str) -> str:
    """``platform | processor model | N cpus (M usable) | python X | jax V on P x K | load 1 5 15``,
    then ``extra``."""
    import jax

    load = " ".join(f"{x:.1f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    parts = [
        platform.platform(),
        cpu_model(),
        f"{os.cpu_count()} cpus ({usable_cpus()} usable)",
        f"python {platform.python_version()}",
    ]
    devices = jax.devices()
    parts.append(f"jax {jax.__version__} on {devices[0].platform} x {len(devices)}")
    parts.append(f"load {load}")
    return " | ".join([*parts, *extra])
