"""The dataset's pruning rules on hand-built scenes (privileged geometry)."""

from __future__ import annotations

import dataclasses

import pytest

from services.bench.pruning import ScenePruner, occluding_neighbours
from services.sim.scene import BoxShape, ObjectSpec, Pose, Scene, TargetSpec, load_scene
from services.sim.service import SCENE_DIR

GREY = (0.5, 0.5, 0.5, 1.0)
DEMO = load_scene(SCENE_DIR / "demo.json")


def box(oid: int, size, xy, name: str = "") -> ObjectSpec:
    pose = Pose((xy[0], xy[1], 0.0))
    return ObjectSpec(oid, name or f"box_{oid}", BoxShape(size), pose, 0.1, 0.8, GREY)


def scene_of(*objects: ObjectSpec) -> Scene:
    return dataclasses.replace(
        DEMO, name="hand_built", objects=objects, target=TargetSpec(1, "the small box")
    )


@pytest.fixture(scope="module")
def pruner():
    return ScenePruner()


def test_only_taller_objects_in_front_within_15_cm_count():
    """In front (towards the camera at x < 0), within 15 cm of the line, taller: only box 2."""
    scene = scene_of(
        box(1, (0.04, 0.04, 0.06), (0.62, 0.0)),  # target
        box(2, (0.05, 0.05, 0.15), (0.52, 0.05)),  # in front, 5 cm aside, taller
        box(3, (0.05, 0.05, 0.15), (0.52, 0.22)),  # in front but 22 cm aside
        box(4, (0.05, 0.05, 0.03), (0.50, -0.05)),  # in front but lower
        box(5, (0.05, 0.05, 0.15), (0.72, 0.0)),  # taller but behind
    )
    tops = {o.id: o.shape.size_m[2] for o in scene.objects}
    assert occluding_neighbours(scene, tops, lateral_m=0.15) == [2]
    assert occluding_neighbours(scene, tops, lateral_m=0.25) == [2, 3]


def test_an_occluder_without_a_grasp_prunes_the_target(pruner):
    """A 12 cm wide tall box in front cannot be grasped (the hand opens 8 cm): pruned."""
    scene = scene_of(
        box(1, (0.04, 0.04, 0.06), (0.62, 0.0)),
        box(2, (0.12, 0.12, 0.16), (0.50, 0.0), name="wide_box"),
    )
    why = pruner(scene)
    assert why is not None and "wide_box" in why and "grasp" in why


def test_a_target_free_to_pick_is_trivial(pruner):
    """A target with nothing around it takes one pick: pruned as trivial."""
    scene = scene_of(box(1, (0.04, 0.04, 0.06), (0.62, 0.0)), box(2, (0.05, 0.05, 0.1), (0.5, 0.3)))
    assert pruner(scene) == "trivial: 1 pick(s)"
    assert pruner.last_order == (1,)


def test_the_demo_pocket_is_kept_with_its_optimal_order(pruner):
    """The demo's occluder (the cereal box) is graspable and the mug needs 4 picks: kept."""
    assert pruner(DEMO) is None
    assert pruner.last_order is not None and len(pruner.last_order) == 4
