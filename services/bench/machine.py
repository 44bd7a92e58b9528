"""The machine an episode ran on, as its record names it (`EpisodeRecord.versions["cpu"]`).

MuJoCo, numpy and BLAS take different SIMD paths on different CPUs, and a last-bit
difference can grow, in a step where a grip is marginal, into a drop or none: the same
code and seed then give another episode. Runs on one machine repeat episode for episode
(`results/2026-12-25-head-check/`), so each record says which CPU made it, and
`benchmarks.compare_runs` says when two runs were made on different ones.
"""

from __future__ import annotations

import platform
from pathlib import Path

CPUINFO = Path("/proc/cpuinfo")
# The widest vector extensions numpy and BLAS dispatch on x86-64, widest first.
SIMD_LEVELS = (("avx512f", "avx512"), ("avx2", "avx2"), ("avx", "avx"), ("sse4_2", "sse4.2"))


def cpu_description(cpuinfo: Path = CPUINFO) -> str:
    """The CPU's model name, architecture and widest SIMD level, e.g. "AMD EPYC; x86_64; avx2".

    Args:
        cpuinfo: Linux's CPU description (elsewhere, or when unreadable, the model comes
            from `platform.processor()` and the SIMD level is left out).
    """
    model, flags = "", set[str]()
    try:
        for line in cpuinfo.read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and not model:
                model = value.strip()
            elif key.strip() == "flags" and not flags:
                flags = set(value.split())
    except OSError:
        pass
    parts = [model or platform.processor() or "unknown CPU", platform.machine() or "unknown"]
    parts += [name for flag, name in SIMD_LEVELS if flag in flags][:1]
    return "; ".join(parts)
