"""A host's cell announcement: round trip through a health reply, and when a run refuses it."""

from __future__ import annotations

import pytest

from protocol.errors import DecodeError
from services.bench.announce import CellInfo, scene_hashes
from services.bench.runner import find_scenes

INFO = CellInfo(
    host="gpu-1", code="abc", sim_flags=("--perturb-mm", "3.0"),
    scenes={"s1": "h1", "s2": "h2"}, policies=("random", "oracle"),
    services=("sim", "planner", "policy/random", "policy/oracle"), cpu="AMD EPYC; x86_64; avx2",
)  # fmt: skip
RUN = {"code": "abc", "sim_flags": ("--perturb-mm", "3.0"), "scenes": {"s1": "h1"},
       "policies": ("random",)}  # fmt: skip


def test_an_announcement_survives_the_health_reply_detail():
    """Every field, the CPU included, comes back from the string-only health detail."""
    detail = INFO.to_detail()
    assert all(isinstance(v, str) for v in detail.values())
    assert CellInfo.from_detail(detail) == INFO


def test_an_announcement_without_a_cpu_is_read_as_an_unknown_one():
    """A cell that predates the CPU field is still a cell, its CPU "" (not announced)."""
    detail = {k: v for k, v in INFO.to_detail().items() if k != "cpu"}
    assert CellInfo.from_detail(detail).cpu == ""


def test_a_matching_cell_is_used_and_each_difference_is_named():
    assert INFO.mismatch(**RUN) == ""
    assert "other code" in INFO.mismatch(**{**RUN, "code": "def"})
    assert "simulator flags" in INFO.mismatch(**{**RUN, "sim_flags": ("--perturb-mm", "0.0")})
    assert "lacks ['s3']" in INFO.mismatch(**{**RUN, "scenes": {"s3": "h3"}})
    assert "['s2'] differ" in INFO.mismatch(**{**RUN, "scenes": {"s2": "other"}})
    assert "serves no dg_select" in INFO.mismatch(**{**RUN, "policies": ("dg_select",)})


@pytest.mark.parametrize(
    "detail",
    [{}, {**INFO.to_detail(), "scenes": "[1]"}, {**INFO.to_detail(), "sim_flags": "{"}],
)
def test_what_is_not_an_announcement_is_a_decode_error(detail):
    with pytest.raises(DecodeError, match="not a cell announcement"):
        CellInfo.from_detail(detail)


def test_scene_hashes_cover_every_scene_file_of_a_folder():
    folder = find_scenes(None, 1)[0].parent
    hashes = scene_hashes(folder)
    assert len(hashes) == len(list(folder.glob("*.json"))) and "demo" in hashes
