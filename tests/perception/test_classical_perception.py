"""Perception without ground truth: the classical backend through the perception service,
and the grounding of a target's words, on a rendered scene whose objects are known.

The scene (`test_segment_classical._scene`): a red box touching a blue box, a green box in
front of a red cylinder, a small yellow box on a large yellow one. The observation handed
to perception has its segmentation zeroed, so nothing of the simulator's truth is there.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from protocol import messages as m
from services.perception.backends import perception_flags
from services.perception.grounding import boxiness, ground, words
from services.perception.pointcloud import CloudConfig, object_clouds
from services.perception.segmentation import Segmenter
from services.perception.service import PerceptionService
from services.sim.scene import save_scene
from services.sim.service import SimConfig, SimService
from tests.perception.test_segment_classical import (
    ALONE,
    BEHIND,
    BESIDE_BLACK,
    BLACK_BOX,
    TOP,
    _scene,
    greys_scene,
)

LEFT_RED_BOX, RIGHT_BLUE_BOX, GREEN_BOX, RED_CYLINDER, BIG_YELLOW, SMALL_YELLOW = 1, 2, 3, 4, 5, 6


@pytest.fixture(scope="module")
def observations(tmp_path_factory) -> tuple[m.Observation, m.Observation, float]:
    """The scene's first observation, the same with the red cylinder gone, the table z."""
    path = Path(tmp_path_factory.mktemp("scene")) / "known.json"
    save_scene(_scene(), path)
    sim = SimService(SimConfig(scene=str(path)))
    first = sim.observe(m.ObserveRequest())
    poses = sim.sim.object_poses()
    sim.sim.place_objects({oid: T for oid, T in poses.items() if oid != BEHIND})
    second = sim.observe(m.ObserveRequest())
    table_z = sim.episode_info(m.EpisodeInfoRequest()).table_z_m
    sim.close()
    return first, second, table_z


def _blind(obs: m.Observation) -> m.Observation:
    """`obs` without the simulator's segmentation."""
    return dataclasses.replace(obs, segmentation=np.zeros_like(obs.segmentation))


def _features(obs: m.Observation) -> tuple[dict[int, float], dict[int, float | None]]:
    clouds = object_clouds(obs.depth_m, obs.segmentation, obs.camera.K, obs.camera.T_world_camera,
                           CloudConfig())  # fmt: skip
    return (
        {c.object_id: float(np.ptp(c.points_world, axis=0).max()) for c in clouds},
        {c.object_id: boxiness(c.normals_world) for c in clouds},
    )


@pytest.mark.parametrize(
    ("description", "expected"),
    [
        ("the blue box", RIGHT_BLUE_BOX),  # only the colour tells it from the red box
        ("the small yellow box", SMALL_YELLOW),  # only the size tells them apart
        ("the large yellow box", BIG_YELLOW),
        ("the red cylinder", RED_CYLINDER),  # only the kind tells it from the red box
        ("the red box", LEFT_RED_BOX),
        ("the purple mug", 0),  # nothing purple: not visible
    ],
)
def test_grounding_names_the_described_object_among_distractors(
    observations, description, expected
):
    obs = observations[0]
    extents, boxy = _features(obs)
    found = ground(description, obs.rgb, obs.segmentation, extents, boxy)
    assert found.object_id == expected, found
    assert (found.confidence > 0) == (expected != 0)


def test_white_and_black_are_named_by_their_lit_faces(tmp_path):
    """A white box's shaded sides are as dark as grey: the words white, black and grey are
    judged by the best-lit pixels, so each box is named right and nothing is grey."""
    path = tmp_path / "greys.json"
    save_scene(greys_scene(), path)
    sim = SimService(SimConfig(scene=str(path)))
    obs = sim.observe(m.ObserveRequest())
    sim.close()
    extents, boxy = _features(obs)
    for description, expected in [
        ("the large white box", ALONE),
        ("the small white box", BESIDE_BLACK),
        ("the black box", BLACK_BOX),
        ("the grey box", 0),
    ]:
        found = ground(description, obs.rgb, obs.segmentation, extents, boxy)
        assert found.object_id == expected, (description, found)


def test_description_words_are_read_as_the_dataset_writes_them():
    """Colour, size sign and the kind's expected boxiness (None: no kind word known)."""
    assert words("The small red mug.") == ("red", -1.0, 0.0)
    assert words("a large box") == (None, 1.0, 1.0)


def test_the_cylinder_gone_the_red_cylinder_is_not_visible(observations):
    obs = observations[1]
    extents, boxy = _features(obs)
    found = ground("the red cylinder", obs.rgb, obs.segmentation, extents, boxy)
    assert found.object_id == 0, found  # the red box is there, but it is a box


def test_classical_perception_finds_objects_and_target_without_the_simulators_truth(
    observations,
):
    first, second, table_z = observations
    service = PerceptionService(segmenter=Segmenter("classical"))

    def perceive(obs: m.Observation) -> m.SceneState:
        return service.perceive(m.PerceiveRequest(
            observation=_blind(obs), target_id=999, episode_id="e",
            target_description="the red cylinder", table_z_m=table_z,
        ))  # fmt: skip

    scene = perceive(first)
    assert not scene.world_ids and len(scene.objects) == 6
    assert scene.target_visible and scene.target_confidence > 0
    truth = first.segmentation
    covered = np.bincount(truth[scene.labels == scene.target_id], minlength=8)
    assert int(np.argmax(covered)) == RED_CYLINDER  # the segment believed is the cylinder
    ids = {int(np.argmax(np.bincount(truth[scene.labels == o.object_id], minlength=8))):
           o.object_id for o in scene.objects}  # fmt: skip
    after = perceive(second)
    assert not after.target_visible and after.target_id == 0
    assert len(after.objects) == 5
    truth2 = second.segmentation
    for o in after.objects:  # every remaining object keeps its id
        true_id = int(np.argmax(np.bincount(truth2[after.labels == o.object_id], minlength=8)))
        assert ids[true_id] == o.object_id
    assert "classical" in service.health_detail()["segmentation"]


def test_ground_truth_perception_is_unchanged_and_the_flag_reaches_perception(observations):
    first, _, _ = observations
    scene = PerceptionService().perceive(
        m.PerceiveRequest(observation=first, target_id=TOP, episode_id="g")
    )
    assert scene.world_ids and scene.target_id == TOP and scene.target_confidence == 1.0
    assert np.array_equal(scene.labels, first.segmentation)
    assert {o.object_id for o in scene.objects} == {1, 2, 3, 4, 5, 6}
    assert perception_flags(type("A", (), {"segmentation": "gt"})()) == ()
    assert perception_flags(type("A", (), {"segmentation": "classical"})()) == (
        "--segmentation", "classical",
    )  # fmt: skip
