"""Scene files: JSON round trip, field-naming validation errors, shape meshes."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import trimesh

from protocol.errors import ConfigError
from services.sim.meshes import shape_parts
from services.sim.scene import (
    BottleShape,
    BowlShape,
    HullShape,
    MugShape,
    Scene,
    load_scene,
    save_scene,
)

DEMO = Path(__file__).resolve().parents[2] / "data" / "scenes" / "demo.json"


@pytest.fixture()
def demo_raw() -> dict:
    return json.loads(DEMO.read_text())


def test_demo_round_trips_through_json(tmp_path: Path) -> None:
    """Loading, saving and loading again gives an identical scene."""
    scene = load_scene(DEMO)
    save_scene(scene, tmp_path / "copy.json")
    again = load_scene(tmp_path / "copy.json")
    assert again == scene
    assert Scene.from_dict(scene.to_dict()) == scene
    assert scene.target.object_id in {o.id for o in scene.objects}
    kinds = {o.shape.kind for o in scene.objects}
    assert {"box", "mug", "bottle"} <= kinds


def test_dataset_scene_with_provenance_round_trips(tmp_path: Path) -> None:
    """A dataset scene keeps its generator version and ORACLE counts through save and load;
    a negative count is named as the bad field."""
    path = sorted(DEMO.parent.glob("clutter_*.json"))[0]
    scene = load_scene(path)
    assert scene.provenance is not None and scene.provenance.oracle_picks >= 2
    save_scene(scene, tmp_path / "copy.json")
    assert load_scene(tmp_path / "copy.json") == scene
    raw = json.loads(path.read_text())
    raw["provenance"]["oracle_picks"] = -1
    with pytest.raises(ConfigError, match=r"provenance\.oracle_picks"):
        Scene.from_dict(raw)


def test_bad_field_is_named(demo_raw: dict) -> None:
    """A negative radius fails with the path of the offending field."""
    raw = copy.deepcopy(demo_raw)
    mug_index = next(i for i, o in enumerate(raw["objects"]) if o["shape"]["kind"] == "mug")
    raw["objects"][mug_index]["shape"]["radius_m"] = -0.01
    with pytest.raises(ConfigError) as err:
        Scene.from_dict(raw)
    assert err.value.evidence["field"] == f"objects[{mug_index}].shape.radius_m"
    assert "must be > 0" in str(err.value)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda r: r["objects"][0]["shape"].update(kind="teapot"), "objects[0].shape.kind"),
        (
            lambda r: r["objects"][0]["pose"].update(quat_wxyz=[1, 1, 0, 0]),
            "objects[0].pose.quat_wxyz",
        ),
        (lambda r: r["objects"][1].update(id=0), "objects[1].id"),
        (lambda r: r["target"].update(object_id=99), "target.object_id"),
        (lambda r: r.update(schema="torc.scene/0"), "schema"),
        (lambda r: r["bin"].pop("floor_z_m"), "bin.floor_z_m"),
        (lambda r: r["objects"][0].update(rgba=[1, 0, 0]), "objects[0].rgba"),
    ],
)
def test_invalid_scenes_name_the_field(demo_raw: dict, edit, field: str) -> None:
    """Each kind of invalid input raises ConfigError whose `field` points at it."""
    raw = copy.deepcopy(demo_raw)
    edit(raw)
    with pytest.raises(ConfigError) as err:
        Scene.from_dict(raw)
    assert err.value.evidence["field"] == field


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    """A missing scene path raises ConfigError, not FileNotFoundError."""
    with pytest.raises(ConfigError):
        load_scene(tmp_path / "nope.json")


HULL = HullShape(((0.0, 0.0, 0.0), (0.04, 0.0, 0.0), (0.0, 0.03, 0.0), (0.01, 0.01, 0.05)))


@pytest.mark.parametrize(
    "shape", [MugShape(0.04, 0.09), BottleShape(0.03, 0.2), BowlShape(0.035, 0.05, 0.02), HULL]
)
def test_mesh_shapes_are_watertight_with_convex_pieces(shape) -> None:
    """Visual meshes are closed; collision pieces are convex and cover the visual bounds."""
    parts = shape_parts(shape)
    assert parts.visual.is_watertight
    assert all(p.is_convex for p in parts.collision)
    union = trimesh.util.concatenate(list(parts.collision))
    assert union.bounds == pytest.approx(parts.visual.bounds, abs=2e-3)
    assert parts.visual.bounds[0][2] == pytest.approx(0.0)  # base frame at the bottom
    if isinstance(shape, MugShape):
        assert len(parts.collision) >= 8  # a concave cup needs a ring of wall pieces


def test_hull_vertices_are_validated_and_round_trip() -> None:
    """A hull keeps its vertices through JSON; too few points or a floating bottom is named."""
    raw = HULL.to_dict()
    assert HullShape.from_dict(json.loads(json.dumps(raw)), "s") == HULL
    with pytest.raises(ConfigError, match=r"s\.vertices_m"):
        HullShape.from_dict({"kind": "hull", "vertices_m": raw["vertices_m"][:3]}, "s")
    lifted = [[x, y, z + 0.01] for x, y, z in raw["vertices_m"]]
    with pytest.raises(ConfigError, match="z = 0"):
        HullShape.from_dict({"kind": "hull", "vertices_m": lifted}, "s")
