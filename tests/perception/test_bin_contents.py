"""What lies in the bin, seen by a segmentation of perception's own (the bin stands beside
the table, outside every segment), so that the deposit can place beside it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from protocol import messages as m
from services.motion.scene import PickScene, bin_from_description
from services.motion.service import BIN_CONTENTS, _bin, _points
from services.perception.segmentation import Segmenter
from services.perception.service import PerceptionService
from services.sim.scene import save_scene
from services.sim.service import SimConfig, SimService
from tests.perception.test_segment_classical import TOP, _scene

BOX_M = 0.05  # the edge of the small box (TOP) put into the bin


@pytest.fixture(scope="module")
def frames(tmp_path_factory) -> tuple[m.Observation, m.Observation, m.EpisodeInfo]:
    """The scene's first observation; the same with its small box in the bin; the info."""
    path = Path(tmp_path_factory.mktemp("scene")) / "known.json"
    save_scene(_scene(), path)
    sim = SimService(SimConfig(scene=str(path)))
    info = sim.episode_info(m.EpisodeInfoRequest())
    empty = sim.observe(m.ObserveRequest())
    poses = sim.sim.object_poses()
    T = np.eye(4)
    T[:3, 3] = info.bin.center_m  # resting on the bin's floor, at its centre
    sim.sim.place_objects({**poses, TOP: T})
    filled = sim.observe(m.ObserveRequest())
    sim.close()
    return empty, filled, info


def _perceive(backend: str, obs: m.Observation, info: m.EpisodeInfo) -> m.SceneState:
    blind = obs if backend == "gt" else dataclasses.replace(
        obs, segmentation=np.zeros_like(obs.segmentation)
    )  # fmt: skip
    request = m.PerceiveRequest(
        observation=blind, target_id=0, target_description="the red cylinder",
        table_z_m=info.table_z_m, bin=info.bin,
    )  # fmt: skip
    return PerceptionService(segmenter=Segmenter(backend)).perceive(request)


def test_the_box_in_the_bin_is_seen_and_the_empty_bin_is_not(frames):
    """The box's points lie inside the bin up to its height; an empty bin (floor, walls)
    gives none; the simulator's segmentation, whose box is a segment, gives no extra."""
    empty, filled, info = frames
    assert len(_perceive("classical", empty, info).bin_contents_world) == 0
    seen = _perceive("classical", filled, info).bin_contents_world
    assert len(seen) >= 10
    (cx, cy, floor_z), (sx, sy) = info.bin.center_m, info.bin.inner_size_m
    assert np.all(np.abs(seen[:, 0] - cx) <= sx / 2) and np.all(np.abs(seen[:, 1] - cy) <= sy / 2)
    assert seen[:, 2].max() == pytest.approx(floor_z + BOX_M, abs=0.01)
    assert _perceive("gt", filled, info).bin_contents_world is None


def test_motion_places_beside_what_perception_saw_in_the_bin(frames):
    """The bin's points reach the pick planner as an obstacle cloud over the bin floor."""
    _, filled, info = frames
    scene = _perceive("classical", filled, info)
    points = _points(scene)
    assert BIN_CONTENTS in points and BIN_CONTENTS not in {o.object_id for o in scene.objects}
    target = scene.objects[0].object_id
    pick = PickScene.build(
        points, target, bin_from_description(_bin(info.bin)), bin_spacing_m=0.01, contact_m=0.01
    )
    assert len(pick.bin_contents_m) >= len(points[BIN_CONTENTS])
