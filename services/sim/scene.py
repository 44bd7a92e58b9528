"""Scene files ("torc.scene/1"): the table, the bin, the objects and which one is the target.

A scene is a tree of frozen dataclasses, loaded from and saved to JSON. Loading validates
every field and raises `ConfigError` whose message starts with the path of the bad field,
e.g. ``objects[2].shape.radius_m: must be > 0, got -0.01``.

Object frames: every object's pose places its *base frame*: origin at the centre of the
object's bottom face, z along the object's up axis. An upright object resting on the table
therefore has position z = 0 (the table top).

Shapes live in `shapes.py` (re-exported here); see there how to add one.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from protocol.errors import ConfigError
from services.sim.shapes import (
    SHAPES,
    BottleShape,
    BowlShape,
    BoxShape,
    CylinderShape,
    HullShape,
    MugShape,
    Shape,
    fail,
    read_number,
    read_section,
    read_text,
    read_vector,
)

SCHEMA = "torc.scene/1"

__all__ = [
    "SCHEMA",
    "SHAPES",
    "BinSpec",
    "BottleShape",
    "BowlShape",
    "BoxShape",
    "CylinderShape",
    "HullShape",
    "MugShape",
    "ObjectSpec",
    "Pose",
    "Provenance",
    "Scene",
    "Shape",
    "TableSpec",
    "TargetSpec",
    "load_scene",
    "save_scene",
]


@dataclass(frozen=True)
class Pose:
    """Rigid pose in the world frame: position [m], unit quaternion (w, x, y, z)."""

    position_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @classmethod
    def from_dict(cls, raw: dict[str, Any], where: str) -> Pose:
        """Parse and normalise (the quaternion must have norm within 1 +- 1e-3)."""
        position = read_vector(raw, "position_m", where, 3)
        quat = read_vector(raw, "quat_wxyz", where, 4)
        norm = math.sqrt(sum(q * q for q in quat))
        if abs(norm - 1.0) > 1e-3:
            raise fail(f"{where}.quat_wxyz", f"must be a unit quaternion, norm is {norm:.4f}")
        if abs(norm - 1.0) > 1e-12:
            quat = tuple(q / norm for q in quat)
        return cls(position, quat)  # type: ignore[arg-type]

    def matrix(self) -> np.ndarray:
        """T_world_object (4, 4)."""
        T = np.eye(4)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(self.quat_wxyz, float))
        T[:3, :3] = R.reshape(3, 3)
        T[:3, 3] = self.position_m
        return T

    @classmethod
    def from_matrix(cls, T: np.ndarray) -> Pose:
        """The pose of a (4, 4) rigid transform."""
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(np.asarray(T, float)[:3, :3]).ravel())
        p = np.asarray(T, float)[:3, 3]
        return cls((float(p[0]), float(p[1]), float(p[2])), tuple(float(v) for v in q))  # type: ignore[arg-type]


@dataclass(frozen=True)
class ObjectSpec:
    """One rigid object. `id` >= 1 is also its segmentation value."""

    id: int
    name: str
    shape: Shape
    pose: Pose
    mass_kg: float
    friction: float  # sliding friction coefficient [-]
    rgba: tuple[float, float, float, float]

    @classmethod
    def from_dict(cls, raw: dict[str, Any], where: str) -> ObjectSpec:
        """Parse one entry of `objects`."""
        oid = raw.get("id")
        if isinstance(oid, bool) or not isinstance(oid, int) or oid < 1:
            raise fail(f"{where}.id", f"must be an integer >= 1, got {oid!r}")
        shape_raw = read_section(raw.get("shape"), f"{where}.shape")
        kind = shape_raw.get("kind")
        if kind not in SHAPES:
            raise fail(f"{where}.shape.kind", f"unknown shape {kind!r}; valid: {sorted(SHAPES)}")
        rgba = read_vector(raw, "rgba", where, 4)
        if not all(0.0 <= c <= 1.0 for c in rgba):
            raise fail(f"{where}.rgba", f"entries must be in [0, 1], got {list(rgba)}")
        return cls(
            id=oid,
            name=read_text(raw, "name", where),
            shape=SHAPES[kind].from_dict(shape_raw, f"{where}.shape"),
            pose=Pose.from_dict(read_section(raw.get("pose"), f"{where}.pose"), f"{where}.pose"),
            mass_kg=read_number(raw, "mass_kg", where, positive=True),
            friction=read_number(raw, "friction", where, positive=True),
            rgba=rgba,  # type: ignore[arg-type]
        )


@dataclass(frozen=True)
class TableSpec:
    """Table box: top face centre `center_m` (x, y, top z), `size_m` (x, y) and `height_m`."""

    center_m: tuple[float, float, float] = (0.60, 0.0, 0.0)
    size_m: tuple[float, float] = (0.70, 0.90)
    height_m: float = 0.75  # thickness from the floor to the top


@dataclass(frozen=True)
class BinSpec:
    """Open deposit box: inner floor centre (x, y), inner size (x, y), wall height [m]."""

    center_m: tuple[float, float] = (0.35, -0.62)
    inner_size_m: tuple[float, float] = (0.30, 0.26)
    wall_height_m: float = 0.10
    floor_z_m: float = -0.05
    wall_thickness_m: float = 0.01


@dataclass(frozen=True)
class TargetSpec:
    """Which object to retrieve, and how a person would name it."""

    object_id: int
    description: str


@dataclass(frozen=True)
class Provenance:
    """Where a generated scene comes from, and its reference figures (dataset scenes only).

    Attributes:
        generator: generator version that made it from `Scene.seed` (e.g. ``torc.generator/2``).
        oracle_picks: the ORACLE's optimal pick count from the start state, the target's pick
            included (0 = not computed).
        oracle_episode_picks: picks the ORACLE took with the real pipeline when the scene was
            kept for the dataset (0 = not run).
    """

    generator: str
    oracle_picks: int = 0
    oracle_episode_picks: int = 0

    @classmethod
    def from_dict(cls, raw: dict[str, Any], where: str) -> Provenance:
        counts = {}
        for key in ("oracle_picks", "oracle_episode_picks"):
            value = raw.get(key, 0)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise fail(f"{where}.{key}", f"must be an integer >= 0, got {value!r}")
            counts[key] = value
        return cls(generator=read_text(raw, "generator", where), **counts)


@dataclass(frozen=True)
class Scene:
    """A whole scene file."""

    name: str
    seed: int
    description: str
    table: TableSpec
    bin: BinSpec
    target: TargetSpec
    objects: tuple[ObjectSpec, ...]
    provenance: Provenance | None = None  # generated scenes only
    schema: str = SCHEMA

    def object(self, object_id: int) -> ObjectSpec:
        """The object with `object_id`; raises `ConfigError` listing the valid ids."""
        for obj in self.objects:
            if obj.id == object_id:
                return obj
        raise ConfigError(f"no object {object_id}", valid_ids=[o.id for o in self.objects])

    @classmethod
    def from_dict(cls, raw: Any) -> Scene:
        """Validate and build a scene from parsed JSON."""
        raw = read_section(raw, "scene")
        if raw.get("schema") != SCHEMA:
            raise fail("schema", f"must be {SCHEMA!r}, got {raw.get('schema')!r}")
        seed = raw.get("seed")
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise fail("seed", f"must be an integer, got {seed!r}")
        t = read_section(raw.get("table"), "table")
        table = TableSpec(
            center_m=read_vector(t, "center_m", "table", 3),  # type: ignore[arg-type]
            size_m=read_vector(t, "size_m", "table", 2),  # type: ignore[arg-type]
            height_m=read_number(t, "height_m", "table", positive=True),
        )
        b = read_section(raw.get("bin"), "bin")
        bin_ = BinSpec(
            center_m=read_vector(b, "center_m", "bin", 2),  # type: ignore[arg-type]
            inner_size_m=read_vector(b, "inner_size_m", "bin", 2),  # type: ignore[arg-type]
            wall_height_m=read_number(b, "wall_height_m", "bin", positive=True),
            floor_z_m=read_number(b, "floor_z_m", "bin"),
            wall_thickness_m=read_number(b, "wall_thickness_m", "bin", positive=True),
        )
        objs_raw = raw.get("objects")
        if not isinstance(objs_raw, list) or not objs_raw:
            raise fail("objects", "must be a non-empty list")
        objects = tuple(
            ObjectSpec.from_dict(read_section(o, f"objects[{i}]"), f"objects[{i}]")
            for i, o in enumerate(objs_raw)
        )
        ids = [o.id for o in objects]
        if len(set(ids)) != len(ids):
            raise fail("objects", f"ids must be unique, got {ids}")
        tg = read_section(raw.get("target"), "target")
        if tg.get("object_id") not in ids:
            raise fail("target.object_id", f"must be one of {ids}, got {tg.get('object_id')!r}")
        target = TargetSpec(tg["object_id"], read_text(tg, "description", "target"))
        prov = raw.get("provenance")
        provenance = (
            None
            if prov is None
            else Provenance.from_dict(read_section(prov, "provenance"), "provenance")
        )
        return cls(
            name=read_text(raw, "name", "scene"),
            seed=seed,
            description=str(raw.get("description", "")),
            table=table,
            bin=bin_,
            target=target,
            objects=objects,
            provenance=provenance,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (the inverse of `from_dict`)."""
        objects = []
        for o in self.objects:
            objects.append(
                {
                    "id": o.id,
                    "name": o.name,
                    "shape": o.shape.to_dict(),
                    "pose": {
                        "position_m": list(o.pose.position_m),
                        "quat_wxyz": list(o.pose.quat_wxyz),
                    },
                    "mass_kg": o.mass_kg,
                    "friction": o.friction,
                    "rgba": list(o.rgba),
                }
            )
        out: dict[str, Any] = {
            "schema": self.schema,
            "name": self.name,
            "seed": self.seed,
            "description": self.description,
            "table": _plain(dataclasses.asdict(self.table)),
            "bin": _plain(dataclasses.asdict(self.bin)),
            "target": dataclasses.asdict(self.target),
            "objects": objects,
        }
        if self.provenance is not None:
            out["provenance"] = dataclasses.asdict(self.provenance)
        return out


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene JSON file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"scene file {path} does not exist", path=str(path))
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not valid JSON ({exc})", path=str(path)) from exc
    return Scene.from_dict(raw)


def save_scene(scene: Scene, path: str | Path) -> None:
    """Write `scene` as indented JSON."""
    Path(path).write_text(json.dumps(scene.to_dict(), indent=2) + "\n")
