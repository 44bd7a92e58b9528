"""Classical segmentation and tracking on rendered scenes whose instances are known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from protocol.errors import InvalidRequest
from services.perception.segment_classical import ClassicalConfig, _instances, segment
from services.perception.segment_tracker import Tracker
from services.robot.model import load_robot
from services.sim.camera import Frame
from services.sim.scene import (
    BinSpec,
    BoxShape,
    CylinderShape,
    ObjectSpec,
    Pose,
    Scene,
    Shape,
    TableSpec,
    TargetSpec,
)
from services.sim.shapes import BowlShape, MugShape
from services.sim.simulator import OBSERVE_Q, Simulator

MIN_IOU = 0.8  # every object's best segment overlaps it at least this much
RED, BLUE, GREEN, YELLOW = (0.85, 0.12, 0.1, 1), (0.15, 0.35, 0.85, 1), (0.15, 0.6, 0.25, 1), (
    0.95, 0.85, 0.2, 1,
)  # fmt: skip
LEFT, RIGHT, BOX, BEHIND, BASE, TOP = 1, 2, 3, 4, 5, 6


def _scene() -> Scene:
    """Three groups far apart on the table: two same-height boxes touching side by side
    (red, blue), a tall cylinder behind a box (seen from the camera at x < 0), and a small
    box stacked on a larger one of the same colour."""
    items: list[tuple[int, Shape, tuple[float, float, float], tuple]] = [
        (LEFT, BoxShape((0.06, 0.07, 0.10)), (0.60, -0.325, 0.0), RED),
        (RIGHT, BoxShape((0.06, 0.07, 0.10)), (0.60, -0.255, 0.0), BLUE),
        (BOX, BoxShape((0.06, 0.12, 0.09)), (0.52, 0.0, 0.0), GREEN),
        (BEHIND, CylinderShape(0.035, 0.14), (0.64, 0.0, 0.0), RED),
        (BASE, BoxShape((0.08, 0.08, 0.08)), (0.60, 0.28, 0.0), YELLOW),
        (TOP, BoxShape((0.05, 0.05, 0.05)), (0.60, 0.28, 0.08), YELLOW),
    ]
    objects = tuple(
        ObjectSpec(oid, f"object_{oid}", shape, Pose(xyz), 0.2, 0.8, rgba)
        for oid, shape, xyz, rgba in items
    )
    return Scene(
        "known", 0, "", TableSpec(), BinSpec(), TargetSpec(BEHIND, "the cylinder"), objects
    )


@pytest.fixture(scope="module")
def frames() -> tuple[Frame, Frame, float]:
    """The scene, then the same with the cylinder gone; and the table height [m]."""
    scene = _scene()
    sim = Simulator(scene, load_robot())
    sim.reset(OBSERVE_Q)
    first = sim.render()
    sim.place_objects({oid: T for oid, T in sim.object_poses().items() if oid != BEHIND})
    second = sim.render()
    sim.close()
    return first, second, scene.table.center_m[2]


def _labels(frame: Frame, table_z_m: float | None) -> np.ndarray:
    return segment(frame.rgb, frame.depth_m, frame.K, frame.T_world_camera, table_z_m)


def _matches(labels: np.ndarray, truth: np.ndarray) -> dict[int, tuple[int, float]]:
    """Object id -> (segment, IoU) of the Hungarian matching on IoU."""
    objects, segments = np.unique(truth[truth > 0]), np.unique(labels[labels > 0])
    iou = np.array(
        [
            [np.sum((truth == o) & (labels == s)) / np.sum((truth == o) | (labels == s))
             for s in segments]
            for o in objects
        ]
    )  # fmt: skip
    rows, cols = linear_sum_assignment(-iou)
    pairs = zip(rows, cols, strict=True)
    return {int(objects[r]): (int(segments[c]), float(iou[r, c])) for r, c in pairs}


@pytest.mark.parametrize("known_table", [True, False], ids=["table_height", "fitted_plane"])
def test_each_object_is_one_segment(frames, known_table):
    """Touching boxes, a cylinder behind a box and a stack give one segment each, IoU >= 0.8."""
    first, _, table_z = frames
    labels = _labels(first, table_z if known_table else None)
    assert len(np.unique(labels[labels > 0])) == 6
    found = _matches(labels, first.segmentation)
    assert set(found) == {LEFT, RIGHT, BOX, BEHIND, BASE, TOP}
    assert min(iou for _, iou in found.values()) >= MIN_IOU, found


def test_ids_stay_when_an_object_leaves(frames):
    """After the cylinder is removed, the other five keep their ids; its id is not reused."""
    first, second, table_z = frames
    tracker = Tracker()
    a = tracker.update(_labels(first, table_z), first.depth_m, first.K, first.T_world_camera)
    b = tracker.update(_labels(second, table_z), second.depth_m, second.K, second.T_world_camera)
    before = {o: s for o, (s, _) in _matches(a, first.segmentation).items()}
    after = {o: s for o, (s, _) in _matches(b, second.segmentation).items()}
    assert set(after) == {LEFT, RIGHT, BOX, BASE, TOP}
    assert all(after[o] == before[o] for o in after)
    assert before[BEHIND] not in np.unique(b)


def test_tracker_gives_new_objects_new_ids():
    """A segment far from every track gets an id above all earlier ones, never a freed one."""
    K, T = np.array([[100.0, 0, 31.5], [0, 100.0, 31.5], [0, 0, 1]]), np.eye(4)
    depth = np.ones((64, 64), np.float32)
    one, two = np.zeros((64, 64), np.int32), np.zeros((64, 64), np.int32)
    one[5:15, 5:15], one[40:50, 40:50] = 1, 2
    two[5:15, 5:15], two[40:50, 5:15] = 7, 3  # the first stays, a new one appears
    tracker = Tracker()
    first = tracker.update(one, depth, K, T)
    second = tracker.update(two, depth, K, T)
    assert second[10, 10] == first[10, 10]
    assert second[45, 10] not in np.unique(first)
    assert second[45, 10] > int(first.max())


def test_a_sliver_behind_a_depth_jump_is_dropped_not_given_to_the_object_in_front():
    """A far object seen as a strip narrower than the cut band has no seed of its own:
    its pixels stay unlabelled, while the near side's cut pixels join the near object."""
    depth = np.full((40, 34), 1.0, np.float32)
    depth[:, 30:] = 1.2  # 20 cm behind: far beyond one depth jump
    fg = np.ones(depth.shape, bool)
    cut = np.zeros(depth.shape, bool)
    cut[:, 28:] = True  # the jump and colour bands cover the whole strip
    labels = _instances(fg, cut, depth, 60, ClassicalConfig())
    assert set(np.unique(labels[:, :30])) == {1}
    assert not labels[:, 30:].any()
    depth[:, 30:] = 1.005  # the same surface a few mm on: the cut pixels join it
    assert set(np.unique(_instances(fg, cut, depth, 60, ClassicalConfig())[:, :32])) == {1}


def test_specks_and_bad_inputs():
    """A frame of bare table gives no segment; images of different sizes raise InvalidRequest."""
    K = np.array([[200.0, 0, 63.5], [0, 200.0, 63.5], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3], T[2, 3] = np.diag([1.0, -1.0, -1.0]), 1.0  # 1 m above the table, looking down
    depth = np.full((128, 128), 1.0, np.float32)
    depth[60:62, 60:62] = 0.9  # a 2x2 px speck 10 cm high
    rgb = np.full((128, 128, 3), 150, np.uint8)
    assert not segment(rgb, depth, K, T, table_z_m=0.0).any()
    with pytest.raises(InvalidRequest):
        segment(rgb[:64], depth, K, T)


MUG, BOWL, MUG_BEHIND = 1, 2, 3


def test_an_open_mug_and_bowl_are_one_segment_each_and_a_box_behind_stays_apart():
    """The rim splits a container's inside from its outside; they are joined again, while a
    box of the mug's colour and height standing right behind it remains its own object."""
    items: list[tuple[int, Shape, tuple[float, float, float], tuple]] = [
        (MUG, MugShape(0.04, 0.10), (0.58, -0.15, 0.0), RED),
        (BOWL, BowlShape(0.07, 0.06, 0.04), (0.58, 0.15, 0.0), BLUE),
        (MUG_BEHIND, BoxShape((0.05, 0.08, 0.10)), (0.67, -0.15, 0.0), RED),
    ]
    objects = tuple(
        ObjectSpec(oid, f"object_{oid}", shape, Pose(xyz), 0.2, 0.8, rgba)
        for oid, shape, xyz, rgba in items
    )
    scene = Scene("containers", 0, "", TableSpec(), BinSpec(), TargetSpec(MUG, "the mug"), objects)
    sim = Simulator(scene, load_robot())
    sim.reset(OBSERVE_Q)
    frame = sim.render()
    sim.close()
    labels = _labels(frame, scene.table.center_m[2])
    matches = _matches(labels, frame.segmentation)
    assert len(np.unique(labels[labels > 0])) == 3, np.unique(labels)
    for oid in (MUG, BOWL, MUG_BEHIND):
        _, iou = matches[oid]
        assert iou >= MIN_IOU, (oid, iou)


WHITE, BLACK = (0.92, 0.92, 0.90, 1), (0.1, 0.1, 0.12, 1)  # the generator's palette
ALONE, BESIDE_BLACK, BLACK_BOX = 1, 2, 3


def greys_scene() -> Scene:
    """A large white box alone; a smaller white box flush beside a black one."""
    items: list[tuple[int, Shape, tuple[float, float, float], tuple]] = [
        (ALONE, BoxShape((0.06, 0.08, 0.12)), (0.58, -0.28, 0.0), WHITE),
        (BESIDE_BLACK, BoxShape((0.06, 0.07, 0.10)), (0.58, -0.035, 0.0), WHITE),
        (BLACK_BOX, BoxShape((0.06, 0.07, 0.10)), (0.58, 0.035, 0.0), BLACK),
    ]
    objects = tuple(
        ObjectSpec(oid, f"object_{oid}", shape, Pose(xyz), 0.2, 0.8, rgba)
        for oid, shape, xyz, rgba in items
    )
    return Scene("greys", 0, "", TableSpec(), BinSpec(), TargetSpec(ALONE, "the box"), objects)


def test_a_white_boxs_lit_and_shaded_faces_are_one_segment_and_a_black_box_beside_stays_apart():
    """A white box's lit top and shaded front differ in lightness more than white and grey
    boxes do, but they face different ways: one segment. A white box flush beside a black
    one (their faces side by side, shaded alike) stays two."""
    scene = greys_scene()
    sim = Simulator(scene, load_robot())
    sim.reset(OBSERVE_Q)
    frame = sim.render()
    sim.close()
    labels = _labels(frame, scene.table.center_m[2])
    assert len(np.unique(labels[labels > 0])) == 3, np.unique(labels)
    for oid, (_, iou) in _matches(labels, frame.segmentation).items():
        assert iou >= MIN_IOU, (oid, iou)
