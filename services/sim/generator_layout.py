"""Drawing objects and packing their footprints on the table for `services.sim.generator`.

Footprints are convex polygons in the table plane (world x, y [m]); objects are packed by
ray-marching away from a placed neighbour until the clearance to every placed footprint
reaches a sampled gap, which gives tight clusters with gaps in `gap_range_m`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from services.sim.generator_config import GeneratorConfig
from services.sim.scene import (
    BottleShape,
    BowlShape,
    BoxShape,
    CylinderShape,
    HullShape,
    MugShape,
    Shape,
)

# Named colours (rgba); names appear in target descriptions. No brown: the table is brown.
PALETTE: dict[str, tuple[float, float, float, float]] = {
    "red": (0.85, 0.12, 0.10, 1.0),
    "orange": (0.95, 0.50, 0.10, 1.0),
    "yellow": (0.95, 0.85, 0.20, 1.0),
    "green": (0.15, 0.60, 0.25, 1.0),
    "blue": (0.15, 0.35, 0.85, 1.0),
    "purple": (0.55, 0.30, 0.70, 1.0),
    "pink": (0.95, 0.50, 0.70, 1.0),
    "white": (0.92, 0.92, 0.90, 1.0),
    "black": (0.10, 0.10, 0.12, 1.0),
    "grey": (0.50, 0.50, 0.52, 1.0),
    "cyan": (0.10, 0.75, 0.80, 1.0),
}
GRASP_WIDTH_M = 0.065  # every object has a horizontal extent at most this [m] (Panda: 0.08)
STACK_MARGIN_M = 0.008  # a stacked object's footprint stays this far inside its base's top
_CIRCLE_SIDES = 16
_MARCH_STEP_M = 0.003
_KIND_WEIGHTS = {"box": 0.3, "cylinder": 0.2, "mug": 0.15, "bottle": 0.15, "bowl": 0.1, "hull": 0.1}
# Bounding-box volume [m^3] above which an object of that kind is called "large".
LARGE_VOLUME_M3 = {
    "box": 6e-4,
    "cylinder": 2.5e-4,
    "mug": 3.5e-4,
    "bottle": 6e-4,
    "bowl": 2.5e-4,
    "hull": 2e-4,
}


@dataclass(frozen=True)
class Item:
    """One drawn object before physics: shape, planar pose, support and material.

    Attributes:
        shape: sizes [m].
        x_m: base-frame x in the world [m].
        y_m: base-frame y in the world [m].
        yaw_rad: rotation about world z [rad].
        z_m: height of the base frame, 0 on the table or the top of its support [m].
        support: index of the item this one rests on, or None on the table.
        colour: palette name.
        mass_kg: mass [kg].
        friction: sliding friction [-].
    """

    shape: Shape
    x_m: float
    y_m: float
    yaw_rad: float
    z_m: float
    support: int | None
    colour: str
    mass_kg: float
    friction: float


def size_word(shape: Shape) -> str:
    """'small' or 'large' from the bounding-box volume against `LARGE_VOLUME_M3`."""
    volume = float(np.prod(shape.bounding_box_m()))
    return "large" if volume > LARGE_VOLUME_M3[shape.kind] else "small"


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def draw_shape(rng: np.random.Generator, role: str) -> Shape:
    """A random shape for `role`: 'hidden', 'occluder', 'base', 'top' or 'any'.

    Every shape has a horizontal extent <= `GRASP_WIDTH_M` so the Panda can grasp it.
    """
    if role == "occluder":  # tall, wide box that shields what stands behind it
        return BoxShape((_u(rng, 0.04, GRASP_WIDTH_M), _u(rng, 0.11, 0.17), _u(rng, 0.17, 0.23)))
    if role == "base":  # low, wide box that carries a stacked object
        return BoxShape((_u(rng, 0.058, GRASP_WIDTH_M), _u(rng, 0.08, 0.14), _u(rng, 0.04, 0.08)))
    kinds = list(_KIND_WEIGHTS)
    if role in ("hidden", "top"):
        kinds = ["box", "cylinder", "mug", "hull"] if role == "hidden" else ["box", "cylinder"]
    weights = np.array([_KIND_WEIGHTS[k] for k in kinds])
    kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
    short = role in ("hidden", "top")
    if kind == "box":
        a = _u(rng, 0.035, 0.042 if role == "top" else 0.06)
        b = _u(rng, 0.035, 0.042 if role == "top" else 0.12)
        return BoxShape((a, b, _u(rng, 0.04, 0.08 if short else 0.18)))
    if kind == "cylinder":
        r = _u(rng, 0.018, 0.021 if role == "top" else 0.032)
        return CylinderShape(r, _u(rng, 0.05, 0.08 if short else 0.16))
    if kind == "mug":
        h = _u(rng, 0.065, 0.085 if short else 0.10)
        return MugShape(
            radius_m=_u(rng, 0.026, 0.032),
            height_m=h,
            handle_reach_m=_u(rng, 0.018, 0.025),
            handle_height_m=0.55 * h,
        )
    if kind == "bowl":
        r = _u(rng, 0.03, 0.5 * GRASP_WIDTH_M)
        return BowlShape(radius_m=r, height_m=_u(rng, 0.035, 0.06), base_radius_m=0.6 * r)
    if kind == "hull":
        return _irregular(rng, height_m=_u(rng, 0.04, 0.07 if short else 0.12))
    return BottleShape(
        radius_m=_u(rng, 0.022, 0.032),
        height_m=_u(rng, 0.14, 0.22),
        neck_radius_m=_u(rng, 0.010, 0.013),
        neck_height_m=_u(rng, 0.035, 0.045),
        shoulder_height_m=_u(rng, 0.025, 0.035),
    )


def _irregular(rng: np.random.Generator, height_m: float) -> HullShape:
    """A rock-like convex blob with a flat bottom: hull of points on a jittered half-ellipsoid.

    Horizontal semi-axes stay within `GRASP_WIDTH_M`; vertices are rounded to 0.1 mm so the
    scene file stays readable.
    """
    a, b = _u(rng, 0.018, 0.5 * GRASP_WIDTH_M), _u(rng, 0.018, 0.5 * GRASP_WIDTH_M)
    angles = np.sort(rng.uniform(0.0, 2 * math.pi, 9))
    base_r = rng.uniform(0.8, 1.0, 9)
    base = np.column_stack([a * base_r * np.cos(angles), b * base_r * np.sin(angles), np.zeros(9)])
    az, el = rng.uniform(0.0, 2 * math.pi, 12), rng.uniform(0.25, 1.0, 12) * 0.5 * math.pi
    top_r = rng.uniform(0.8, 1.0, 12)
    top = np.column_stack(
        [
            a * top_r * np.cos(el) * np.cos(az),
            b * top_r * np.cos(el) * np.sin(az),
            height_m * top_r * np.sin(el),
        ]
    )
    points = np.round(np.vstack([base, top]), 4)
    hull = points[ConvexHull(points).vertices]
    return HullShape(tuple((float(x), float(y), float(z)) for x, y, z in hull))


def footprint_local(shape: Shape) -> np.ndarray:
    """Convex footprint polygon (N, 2) [m] in the base frame, counter-clockwise."""
    if isinstance(shape, BoxShape):
        hx, hy = 0.5 * shape.size_m[0], 0.5 * shape.size_m[1]
        return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    if isinstance(shape, HullShape):
        xy = np.asarray(shape.vertices_m)[:, :2]
        return xy[ConvexHull(xy).vertices]  # counter-clockwise in 2-D
    if not isinstance(shape, (CylinderShape, MugShape, BottleShape, BowlShape)):
        raise TypeError(f"no footprint for shape kind {shape.kind!r}")
    radius = shape.radius_m / math.cos(math.pi / _CIRCLE_SIDES)  # circumscribes the circle
    angles = np.linspace(0.0, 2 * math.pi, _CIRCLE_SIDES, endpoint=False)
    ring = radius * np.column_stack([np.cos(angles), np.sin(angles)])
    if isinstance(shape, MugShape):  # the handle's outer corners on +x, then take the hull
        reach, t = shape.radius_m + shape.handle_reach_m, 0.5 * shape.handle_thickness_m
        points = np.vstack([[[reach, -t], [reach, t]], ring])
        ring = points[ConvexHull(points).vertices]  # counter-clockwise in 2-D
    return ring


def footprint(item: Item) -> np.ndarray:
    """World footprint polygon (N, 2) [m] of `item`."""
    c, s = math.cos(item.yaw_rad), math.sin(item.yaw_rad)
    return footprint_local(item.shape) @ np.array([[c, s], [-s, c]]) + (item.x_m, item.y_m)


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (P, S) from points p (P, 2) to segments a-b (S, 2 each)."""
    ab = b - a
    t = np.einsum("psk,sk->ps", p[:, None, :] - a[None], ab) / np.einsum("sk,sk->s", ab, ab)
    closest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - closest, axis=-1)


def _separated(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex polygons."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.column_stack([edges[:, 1], -edges[:, 0]])
        pa, pb = a @ normals.T, b @ normals.T
        if np.any((pa.max(axis=0) < pb.min(axis=0)) | (pb.max(axis=0) < pa.min(axis=0))):
            return True
    return False


def clearance_m(a: np.ndarray, b: np.ndarray) -> float:
    """Distance [m] between two convex polygons; 0 when they overlap."""
    if not _separated(a, b):
        return 0.0
    ra, rb = np.roll(a, -1, axis=0), np.roll(b, -1, axis=0)
    return float(
        min(_point_segment_distance(a, b, rb).min(), _point_segment_distance(b, a, ra).min())
    )


class Packer:
    """Places footprints on the table one at a time; keeps what was placed.

    Args:
        rng: the scene's random generator (the only source of randomness).
        config: region, gap range and tries.
    """

    def __init__(self, rng: np.random.Generator, config: GeneratorConfig) -> None:
        self.rng, self.config = rng, config
        self.polygons: list[np.ndarray] = []
        self.centres: list[np.ndarray] = []
        self.radii: list[float] = []

    def _inside(self, poly: np.ndarray) -> bool:
        (x0, x1), hy = self.config.region_x_m, self.config.region_half_y_m
        return bool(
            poly[:, 0].min() >= x0 and poly[:, 0].max() <= x1 and np.abs(poly[:, 1]).max() <= hy
        )

    def _clear(self, poly: np.ndarray, centre: np.ndarray, radius: float, gap: float) -> bool:
        for other, c, r in zip(self.polygons, self.centres, self.radii, strict=True):
            if np.linalg.norm(centre - c) - radius - r >= gap:
                continue  # bounding circles already far enough apart
            if clearance_m(poly, other) < gap:
                return False
        return True

    def _add(self, poly: np.ndarray, centre: np.ndarray, radius: float) -> None:
        self.polygons.append(poly)
        self.centres.append(centre)
        self.radii.append(radius)

    def place_at(self, shape: Shape, x_m: float, y_m: float, yaw_rad: float) -> bool:
        """Add `shape` at (x [m], y [m], yaw [rad]) if it is inside the region and clear."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        local = footprint_local(shape)
        centre = np.array([x_m, y_m])
        poly = local @ np.array([[c, s], [-s, c]]) + centre
        radius = float(np.linalg.norm(local, axis=1).max())
        if not (
            self._inside(poly) and self._clear(poly, centre, radius, self.config.gap_range_m[0])
        ):
            return False
        self._add(poly, centre, radius)
        return True

    def place(
        self, shape: Shape, toward: tuple[float, float] | None = None, anchor: int | None = None
    ) -> tuple[float, float, float] | None:
        """Find (x [m], y [m], yaw [rad]) for `shape`, or None when no try fits.

        Args:
            shape: the object to place.
            toward: march from the anchor in this world direction (x, y) and turn the
                shape's local x along it; random directions and yaw when None.
            anchor: index of the placed footprint to march from; random when None.
        """
        cfg, rng = self.config, self.rng
        local = footprint_local(shape)
        radius = float(np.linalg.norm(local, axis=1).max())
        for _ in range(cfg.placement_tries):
            gap = _u(rng, *cfg.gap_range_m)
            if toward is not None:
                yaw = math.atan2(toward[1], toward[0])
                direction = np.asarray(toward, float) / np.linalg.norm(toward)
            else:
                yaw = _u(rng, -math.pi, math.pi)
                angle = _u(rng, -math.pi, math.pi)
                direction = np.array([math.cos(angle), math.sin(angle)])
            c, s = math.cos(yaw), math.sin(yaw)
            rot = np.array([[c, s], [-s, c]])
            if not self.polygons or (anchor is None and rng.random() < cfg.new_cluster_probability):
                start = np.array(
                    [_u(rng, *cfg.region_x_m), _u(rng, -cfg.region_half_y_m, cfg.region_half_y_m)]
                )
                candidates = [start]
            else:
                k = anchor if anchor is not None else int(rng.integers(len(self.polygons)))
                reach = self.radii[k] + radius + cfg.gap_range_m[1]
                steps = np.arange(0.0, reach + _MARCH_STEP_M, _MARCH_STEP_M)
                candidates = [self.centres[k] + d * direction for d in steps]
            for centre in candidates:
                poly = local @ rot + centre
                if self._clear(poly, centre, radius, gap):
                    if self._inside(poly):
                        self._add(poly, centre, radius)
                        return float(centre[0]), float(centre[1]), yaw
                    break  # the first free spot on this ray is off the region: next try
        return None
