"""The CPU an episode record names (services/bench/machine.py)."""

from __future__ import annotations

import platform

from services.bench.machine import cpu_description

CPUINFO = """processor\t: 0
model name\t: AMD EPYC 9B14
flags\t\t: fpu sse4_2 avx avx2 fma avx512f avx512bw
processor\t: 1
model name\t: AMD EPYC 9B14
flags\t\t: fpu sse4_2 avx avx2 fma avx512f avx512bw
"""


def test_the_model_the_architecture_and_the_widest_simd_level(tmp_path):
    """From /proc/cpuinfo: the first model name and the widest of the SIMD flags."""
    path = tmp_path / "cpuinfo"
    path.write_text(CPUINFO)
    assert cpu_description(path) == f"AMD EPYC 9B14; {platform.machine()}; avx512"
    path.write_text(CPUINFO.replace(" avx512f avx512bw", ""))
    assert cpu_description(path) == f"AMD EPYC 9B14; {platform.machine()}; avx2"


def test_without_a_cpuinfo_the_platform_names_the_processor(tmp_path):
    """No /proc/cpuinfo (another OS): the platform's processor name, no SIMD level."""
    got = cpu_description(tmp_path / "missing")
    assert got == f"{platform.processor() or 'unknown CPU'}; {platform.machine() or 'unknown'}"


def test_this_machine_is_described():
    """Here the description names at least a model and an architecture."""
    assert len(cpu_description().split("; ")) >= 2
