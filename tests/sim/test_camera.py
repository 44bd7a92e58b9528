"""The camera's two-pass frame against mujoco.Renderer's three passes, pixel for pixel."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from services.robot.model import load_robot
from services.sim.camera import Camera
from services.sim.scene import load_scene
from services.sim.simulator import OBSERVE_Q, Simulator
from services.sim.world import CAMERA_NAME, HIDDEN_GROUP, object_body_name

SCENES = Path(__file__).resolve().parents[2] / "data" / "scenes"


@pytest.mark.parametrize("scene", ["demo", "clutter_0000"])
def test_frame_equals_mujoco_renderers_rgb_depth_and_segmentation(scene: str) -> None:
    """RGB, metric depth and object ids are exactly what mujoco.Renderer gives in its
    colour, depth and segmentation passes (ids mapped from geoms to objects), and the
    segmentation-only render gives the same ids."""
    sim = Simulator(load_scene(SCENES / f"{scene}.json"), load_robot(), 160, 120)
    sim.reset(OBSERVE_Q)
    sim.settle(0.2)
    ids = [o.id for o in sim.scene.objects]
    camera = Camera(sim.model, ids, 160, 120)
    frame = camera.render(sim.data)

    reference = mujoco.Renderer(sim.model, height=120, width=160)
    option = mujoco.MjvOption()
    option.geomgroup[HIDDEN_GROUP] = 0
    reference.update_scene(sim.data, camera=CAMERA_NAME, scene_option=option)
    rgb = reference.render()
    reference.enable_depth_rendering()
    depth = reference.render()
    reference.enable_segmentation_rendering()
    seg = reference.render()
    reference.close()
    geom_object = np.zeros(sim.model.ngeom, np.int32)  # geom id -> object id, 0 = none
    for oid in ids:
        body = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, object_body_name(oid))
        geom_object[sim.model.geom_bodyid == body] = oid
    is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
    objects = np.where(is_geom, geom_object[np.where(is_geom, seg[..., 0], 0)], 0)

    assert np.array_equal(frame.rgb, rgb)
    assert frame.depth_m.dtype == np.float32 and np.array_equal(frame.depth_m, depth)
    assert np.array_equal(frame.segmentation, objects)
    assert set(np.unique(objects)) - {0}, "some object must be in view"
    assert np.array_equal(camera.segmentation(sim.data), objects)
    camera.close()
    sim.close()
