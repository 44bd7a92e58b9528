"""Procedural cluttered scenes: counts, settled placement, hidden target, determinism, I/O."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from protocol.errors import ConfigError
from services.robot import load_robot
from services.sim.camera import Camera
from services.sim.generator import GeneratorConfig, generate_scene, object_visibility
from services.sim.generator_layout import PALETTE, clearance_m
from services.sim.scene import Scene, load_scene, save_scene
from services.sim.simulator import OBSERVE_Q, Simulator
from services.sim.world import object_body_name

SEEDS = (0, 1)
CONFIG = GeneratorConfig()


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def scenes(robot) -> dict[int, Scene]:
    return {seed: generate_scene(seed, CONFIG) for seed in SEEDS}


@pytest.fixture(scope="module")
def sims(scenes, robot) -> dict[int, Simulator]:
    out = {}
    for seed, scene in scenes.items():
        sim = Simulator(scene, robot, *CONFIG.render_size_px)
        sim.reset(OBSERVE_Q)
        out[seed] = sim
    return out


def test_object_count_and_unique_ids(scenes) -> None:
    """Every scene has 8-20 objects with unique ids, masses and frictions in range."""
    for scene in scenes.values():
        ids = [o.id for o in scene.objects]
        assert 8 <= len(ids) <= 20
        assert len(set(ids)) == len(ids)
        assert all(0.05 <= o.mass_kg <= 0.4 and 0.5 <= o.friction <= 1.0 for o in scene.objects)
        assert all(min(o.shape.bounding_box_m()[:2]) <= 0.065 for o in scene.objects)
        assert {o.rgba for o in scene.objects} <= set(PALETTE.values())


def test_settled_objects_on_table_upright_and_apart(scenes, sims) -> None:
    """Settled objects lie in the region, upright, and penetrate each other by < 3 mm."""
    for seed, scene in scenes.items():
        for o in scene.objects:
            x, y, z = o.pose.position_m
            assert 0.38 <= x <= 0.72 and abs(y) <= 0.25 and z > -0.005
            w = o.pose.quat_wxyz
            up_z = 1.0 - 2.0 * (w[1] ** 2 + w[2] ** 2)  # R[2, 2] of the quaternion
            assert math.degrees(math.acos(min(1.0, up_z))) <= CONFIG.max_tilt_deg
        sim = sims[seed]
        m, d = sim.model, sim.data
        bodies = {
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, object_body_name(o.id))
            for o in scene.objects
        }
        depths = [
            c.dist
            for c in d.contact[: d.ncon]
            if m.geom_bodyid[c.geom1] in bodies and m.geom_bodyid[c.geom2] in bodies
        ]
        assert min(depths, default=0.0) > -CONFIG.max_penetration_m


def test_scenes_have_stacks(scenes) -> None:
    """Some object rests on another one (its base is well above the table)."""
    for scene in scenes.values():
        assert any(o.pose.position_m[2] > 0.03 for o in scene.objects)


def test_target_is_hidden_and_described(scenes, sims) -> None:
    """The target is a scene object, named by colour and kind, and < 30% visible."""
    for seed, scene in scenes.items():
        target = scene.object(scene.target.object_id)
        colour = next(name for name, rgba in PALETTE.items() if rgba == target.rgba)
        words = scene.target.description.split()
        assert colour in words and target.shape.kind in words
        same = [
            o for o in scene.objects if o.shape.kind == target.shape.kind and o.rgba == target.rgba
        ]
        assert same == [target]
        camera = Camera(sims[seed].model, [o.id for o in scene.objects], *CONFIG.render_size_px)
        try:
            vis = object_visibility(sims[seed], camera, [target.id])[target.id]
        finally:
            camera.close()
        assert vis.alone_px >= CONFIG.min_alone_pixels
        assert vis.fraction < CONFIG.max_visible_fraction


def test_same_seed_same_scene_other_seed_differs(scenes) -> None:
    """Regenerating seed 0 gives an identical dict; seed 1 gives a different one."""
    again = generate_scene(SEEDS[0], CONFIG)
    assert again.to_dict() == scenes[SEEDS[0]].to_dict()
    assert scenes[SEEDS[0]].to_dict() != scenes[SEEDS[1]].to_dict()


def test_round_trips_through_json(scenes, tmp_path: Path) -> None:
    """save_scene then load_scene returns the same scene."""
    scene = scenes[SEEDS[0]]
    save_scene(scene, tmp_path / "gen.json")
    loaded = load_scene(tmp_path / "gen.json")
    assert loaded.to_dict() == scene.to_dict()
    assert loaded.bin.center_m == (0.35, -0.64) and loaded.bin.wall_height_m == 0.20


def test_clearance_of_polygons() -> None:
    """Two unit squares 0.5 apart have clearance 0.5; overlapping ones have 0."""
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert clearance_m(sq, np.add(sq, (1.5, 0.0))) == pytest.approx(0.5)
    assert clearance_m(sq, np.add(sq, (0.5, 0.5))) == 0.0


def test_bad_config_names_field() -> None:
    """An inverted object range fails with the field's name."""
    with pytest.raises(ConfigError, match="min_objects"):
        GeneratorConfig(min_objects=12, max_objects=9)
