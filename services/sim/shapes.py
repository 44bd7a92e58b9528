"""Object shapes of scene files, and the JSON field readers that validate them.

Every shape is a frozen dataclass with a unique `kind` (the JSON discriminator) and its sizes
in [m] as fields. To add a shape: subclass `Shape`, list its parameters as fields (vectors in
`_VECTOR_FIELDS`, or override `from_dict`/`to_dict` as `HullShape` does), register it in
`SHAPES`, and give `meshes.BUILDERS` a mesh builder.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

from protocol.errors import ConfigError


def fail(field: str, message: str) -> ConfigError:
    return ConfigError(f"{field}: {message}", field=field)


def read_number(raw: dict[str, Any], key: str, where: str, *, positive: bool = False) -> float:
    if key not in raw:
        raise fail(f"{where}.{key}", "missing")
    value = raw[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise fail(f"{where}.{key}", f"must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise fail(f"{where}.{key}", f"must be > 0, got {value!r}")
    return float(value)


def read_vector(raw: dict[str, Any], key: str, where: str, n: int) -> tuple[float, ...]:
    if key not in raw:
        raise fail(f"{where}.{key}", "missing")
    value = raw[key]
    if not isinstance(value, list | tuple) or len(value) != n:
        raise fail(f"{where}.{key}", f"must be a list of {n} numbers, got {value!r}")
    items = {f"{i}": v for i, v in enumerate(value)}
    return tuple(read_number(items, f"{i}", f"{where}.{key}") for i in range(n))


def read_text(raw: dict[str, Any], key: str, where: str) -> str:
    value = raw.get(key)
    if not isinstance(value, str) or not value:
        raise fail(f"{where}.{key}", f"must be a non-empty string, got {value!r}")
    return value


def read_section(raw: Any, where: str) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise fail(where, f"must be an object, got {type(raw).__name__}")
    return raw


@dataclass(frozen=True)
class Shape:
    """Base of all object shapes; subclasses hold sizes in [m]."""

    kind: ClassVar[str] = ""

    @classmethod
    def from_dict(cls, raw: dict[str, Any], where: str) -> Shape:
        """Build the shape from its JSON fields (all numbers, all > 0)."""
        vectors = _VECTOR_FIELDS.get(cls.kind, {})
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name in vectors:
                values[f.name] = read_vector(raw, f.name, where, vectors[f.name])
                if min(values[f.name]) <= 0:
                    raise fail(f"{where}.{f.name}", f"entries must be > 0, got {raw[f.name]!r}")
            elif f.name not in raw and f.default is not dataclasses.MISSING:
                values[f.name] = f.default
            else:
                values[f.name] = read_number(raw, f.name, where, positive=True)
        shape = cls(**values)
        shape.check(where)
        return shape

    def to_dict(self) -> dict[str, Any]:
        """JSON fields, including the `kind` discriminator."""
        out: dict[str, Any] = {"kind": self.kind}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    def check(self, where: str) -> None:
        """Cross-field checks; raise `ConfigError` naming the field."""

    def bounding_box_m(self) -> tuple[float, float, float]:
        """Full extents (x, y, z) [m] of the shape in its base frame."""
        raise NotImplementedError


@dataclass(frozen=True)
class BoxShape(Shape):
    """Box with full extents `size_m` (x, y, z) [m]."""

    kind: ClassVar[str] = "box"
    size_m: tuple[float, float, float]

    def bounding_box_m(self) -> tuple[float, float, float]:
        return self.size_m


@dataclass(frozen=True)
class CylinderShape(Shape):
    """Upright cylinder, radius and height in [m]."""

    kind: ClassVar[str] = "cylinder"
    radius_m: float
    height_m: float

    def bounding_box_m(self) -> tuple[float, float, float]:
        return (2 * self.radius_m, 2 * self.radius_m, self.height_m)


@dataclass(frozen=True)
class MugShape(Shape):
    """Open cylindrical cup with a handle on its +x side; sizes in [m]."""

    kind: ClassVar[str] = "mug"
    radius_m: float  # outer radius of the wall
    height_m: float
    wall_m: float = 0.005  # wall and bottom thickness
    handle_reach_m: float = 0.025  # how far the handle sticks out beyond the wall
    handle_height_m: float = 0.05  # vertical extent of the handle
    handle_thickness_m: float = 0.008

    def check(self, where: str) -> None:
        if self.wall_m >= self.radius_m:
            raise fail(f"{where}.wall_m", f"must be < radius_m={self.radius_m}")
        if self.handle_height_m >= self.height_m:
            raise fail(f"{where}.handle_height_m", f"must be < height_m={self.height_m}")

    def bounding_box_m(self) -> tuple[float, float, float]:
        d = 2 * self.radius_m
        return (d + self.handle_reach_m, d, self.height_m)


@dataclass(frozen=True)
class BottleShape(Shape):
    """Bottle: cylindrical body, conical shoulder, cylindrical neck; sizes in [m]."""

    kind: ClassVar[str] = "bottle"
    radius_m: float
    height_m: float  # total height, body + shoulder + neck
    neck_radius_m: float = 0.012
    neck_height_m: float = 0.04
    shoulder_height_m: float = 0.03

    def check(self, where: str) -> None:
        if self.neck_radius_m >= self.radius_m:
            raise fail(f"{where}.neck_radius_m", f"must be < radius_m={self.radius_m}")
        if self.neck_height_m + self.shoulder_height_m >= self.height_m:
            raise fail(f"{where}.neck_height_m", "neck + shoulder must be shorter than height_m")

    def bounding_box_m(self) -> tuple[float, float, float]:
        return (2 * self.radius_m, 2 * self.radius_m, self.height_m)


@dataclass(frozen=True)
class BowlShape(Shape):
    """Open bowl: a flat round foot and a conical wall flaring up to the rim; sizes in [m]."""

    kind: ClassVar[str] = "bowl"
    radius_m: float  # outer radius at the rim
    height_m: float
    base_radius_m: float  # outer radius of the flat bottom
    wall_m: float = 0.005  # wall and bottom thickness

    def check(self, where: str) -> None:
        if self.base_radius_m >= self.radius_m:
            raise fail(f"{where}.base_radius_m", f"must be < radius_m={self.radius_m}")
        if self.wall_m >= min(self.base_radius_m, self.height_m):
            raise fail(f"{where}.wall_m", "must be below base_radius_m and height_m")

    def bounding_box_m(self) -> tuple[float, float, float]:
        return (2 * self.radius_m, 2 * self.radius_m, self.height_m)


MIN_HULL_VERTICES = 4


@dataclass(frozen=True)
class HullShape(Shape):
    """Irregular convex object: the convex hull of `vertices_m` [m] in its base frame.

    The lowest vertices lie at z = 0 (the base frame is on the bottom face); the scene file
    lists every vertex, so the mesh is in the file itself.
    """

    kind: ClassVar[str] = "hull"
    vertices_m: tuple[tuple[float, float, float], ...]

    @classmethod
    def from_dict(cls, raw: dict[str, Any], where: str) -> HullShape:
        value = raw.get("vertices_m")
        if not isinstance(value, list) or len(value) < MIN_HULL_VERTICES:
            raise fail(
                f"{where}.vertices_m", f"must be a list of >= {MIN_HULL_VERTICES} [x, y, z] points"
            )
        points = {f"{i}": v for i, v in enumerate(value)}
        vertices = tuple(
            read_vector(points, f"{i}", f"{where}.vertices_m", 3) for i in range(len(value))
        )
        shape = cls(vertices)  # type: ignore[arg-type]
        shape.check(where)
        return shape

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "vertices_m": [list(v) for v in self.vertices_m]}

    def check(self, where: str) -> None:
        lowest = min(v[2] for v in self.vertices_m)
        if abs(lowest) > 1e-6:
            raise fail(f"{where}.vertices_m", f"the lowest vertex must be at z = 0, got {lowest}")
        extent = self.bounding_box_m()
        if min(extent) <= 1e-4:
            raise fail(f"{where}.vertices_m", f"the hull is flat, extents {extent}")

    def bounding_box_m(self) -> tuple[float, float, float]:
        lo = [min(v[i] for v in self.vertices_m) for i in range(3)]
        hi = [max(v[i] for v in self.vertices_m) for i in range(3)]
        return (hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])


_VECTOR_FIELDS: dict[str, dict[str, int]] = {"box": {"size_m": 3}}
SHAPES: dict[str, type[Shape]] = {
    s.kind: s for s in (BoxShape, CylinderShape, MugShape, BottleShape, BowlShape, HullShape)
}
