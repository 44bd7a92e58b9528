"""Triangle meshes of scene shapes, in the object's base frame (bottom-face centre, z up).

Every builder returns `MeshParts`: one watertight visual mesh and the convex pieces that
MuJoCo collides with (MuJoCo takes the convex hull of each collision mesh, so a concave
object such as a mug must be split: a ring of wall boxes, a bottom disc, handle bars).
"""

from __future__ import annotations

import itertools
import typing
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

from protocol.errors import ConfigError
from services.sim.scene import (
    BottleShape,
    BowlShape,
    BoxShape,
    CylinderShape,
    HullShape,
    MugShape,
    Shape,
)

_SECTIONS = 32  # facets around a circle in visual and collision meshes


@dataclass(frozen=True)
class MeshParts:
    """Visual mesh and convex collision pieces of one shape, both in the base frame [m]."""

    visual: trimesh.Trimesh
    collision: tuple[trimesh.Trimesh, ...]


def _box(
    extents_m: tuple[float, float, float],
    center_m: tuple[float, float, float],
    yaw_rad: float = 0.0,
) -> trimesh.Trimesh:
    """Box with full `extents_m`, rotated `yaw_rad` about z, centred at `center_m`."""
    transform = trimesh.transformations.rotation_matrix(yaw_rad, (0, 0, 1))
    transform[:3, 3] = center_m
    return trimesh.creation.box(extents=extents_m, transform=transform)


def _cylinder(
    radius_m: float, z0_m: float, z1_m: float, sections: int = _SECTIONS
) -> trimesh.Trimesh:
    """Upright cylinder from height `z0_m` to `z1_m`."""
    transform = trimesh.transformations.translation_matrix((0, 0, 0.5 * (z0_m + z1_m)))
    return trimesh.creation.cylinder(
        radius=radius_m, height=z1_m - z0_m, sections=sections, transform=transform
    )


def _frustum(r0_m: float, z0_m: float, r1_m: float, z1_m: float) -> trimesh.Trimesh:
    """Convex cone frustum between two horizontal circles."""
    angles = np.linspace(0.0, 2 * np.pi, _SECTIONS, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    points = np.vstack(
        [
            np.column_stack([r0_m * ring, np.full(_SECTIONS, z0_m)]),
            np.column_stack([r1_m * ring, np.full(_SECTIONS, z1_m)]),
        ]
    )
    return trimesh.convex.convex_hull(points)


def _revolve(profile_rz: list[tuple[float, float]]) -> trimesh.Trimesh:
    """Solid of revolution of a (radius, z) polyline that starts and ends on the axis."""
    mesh = trimesh.creation.revolve(np.asarray(profile_rz, float), sections=_SECTIONS)
    if not mesh.is_watertight:
        raise ConfigError("revolved mesh is not watertight", profile=profile_rz)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def mug_parts(shape: MugShape, wall_pieces: int = 12) -> MeshParts:
    """Mug: revolved cup body plus a C-shaped handle on +x.

    Args:
        shape: mug sizes [m].
        wall_pieces: number of boxes in the collision ring of the wall.
    """
    r, h, w = shape.radius_m, shape.height_m, shape.wall_m
    body = _revolve([(0.0, 0.0), (r, 0.0), (r, h), (r - w, h), (r - w, w), (0.0, w)])

    t, reach, hh = shape.handle_thickness_m, shape.handle_reach_m, shape.handle_height_m
    z_mid = 0.55 * h
    bar_len = reach + 0.5 * w  # horizontal bars start inside the wall
    x_bar = r - 0.5 * w + 0.5 * bar_len
    handle = [
        _box((bar_len, t, t), (x_bar, 0.0, z_mid + 0.5 * hh - 0.5 * t)),
        _box((bar_len, t, t), (x_bar, 0.0, z_mid - 0.5 * hh + 0.5 * t)),
        _box((t, t, hh), (r + reach - 0.5 * t, 0.0, z_mid)),
    ]

    chord = 2.0 * r * np.tan(np.pi / wall_pieces)  # covers the outer circle without gaps
    wall = [
        _box(
            (w, chord, h - w),
            (np.cos(a) * (r - 0.5 * w), np.sin(a) * (r - 0.5 * w), 0.5 * (h + w)),
            yaw_rad=a,
        )
        for a in np.linspace(0.0, 2 * np.pi, wall_pieces, endpoint=False)
    ]
    bottom = _cylinder(r, 0.0, w, sections=16)
    visual = typing.cast(trimesh.Trimesh, trimesh.util.concatenate([body, *handle]))
    return MeshParts(visual=visual, collision=(bottom, *wall, *handle))


def bottle_parts(shape: BottleShape) -> MeshParts:
    """Bottle: cylinder body, cone-frustum shoulder, cylinder neck (three convex pieces)."""
    r, rn, h = shape.radius_m, shape.neck_radius_m, shape.height_m
    z_shoulder = h - shape.neck_height_m - shape.shoulder_height_m
    z_neck = h - shape.neck_height_m
    visual = _revolve([(0.0, 0.0), (r, 0.0), (r, z_shoulder), (rn, z_neck), (rn, h), (0.0, h)])
    collision = (
        _cylinder(r, 0.0, z_shoulder, sections=24),
        _frustum(r, z_shoulder, rn, z_neck),
        _cylinder(rn, z_neck, h, sections=16),
    )
    return MeshParts(visual=visual, collision=collision)


def box_parts(shape: BoxShape) -> MeshParts:
    """Box: one piece."""
    mesh = _box(shape.size_m, (0.0, 0.0, 0.5 * shape.size_m[2]))
    return MeshParts(visual=mesh, collision=(mesh,))


def cylinder_parts(shape: CylinderShape) -> MeshParts:
    """Cylinder: one piece."""
    mesh = _cylinder(shape.radius_m, 0.0, shape.height_m)
    return MeshParts(visual=mesh, collision=(mesh,))


def bowl_parts(shape: BowlShape, wall_pieces: int = 16) -> MeshParts:
    """Bowl: revolved shell; collision is the foot disc and a ring of convex wall sectors.

    Args:
        shape: bowl sizes [m].
        wall_pieces: number of convex sectors in the collision ring of the wall.
    """
    r, rb, h, w = shape.radius_m, shape.base_radius_m, shape.height_m, shape.wall_m

    def outer(z: float) -> float:  # outer wall radius at height z
        return rb + (r - rb) * z / h

    visual = _revolve([(0.0, 0.0), (rb, 0.0), (r, h), (r - w, h), (outer(w) - w, w), (0.0, w)])
    angles = np.linspace(0.0, 2 * np.pi, wall_pieces + 1)
    wall = []
    for a0, a1 in itertools.pairwise(angles):
        ring = [(np.cos(a), np.sin(a)) for a in (a0, a1)]
        points = [
            (rad * c / np.cos(0.5 * (a1 - a0)), rad * s_ / np.cos(0.5 * (a1 - a0)), z)
            for c, s_ in ring
            for z, rad in ((w, outer(w)), (w, outer(w) - w), (h, r), (h, r - w))
        ]
        wall.append(trimesh.convex.convex_hull(np.asarray(points)))
    return MeshParts(visual=visual, collision=(_cylinder(rb, 0.0, w, sections=24), *wall))


def hull_parts(shape: HullShape) -> MeshParts:
    """Irregular convex object: one convex piece, also its visual mesh."""
    mesh = trimesh.convex.convex_hull(np.asarray(shape.vertices_m, float))
    return MeshParts(visual=mesh, collision=(mesh,))


BUILDERS: dict[str, Callable[..., MeshParts]] = {
    "box": box_parts,
    "cylinder": cylinder_parts,
    "mug": mug_parts,
    "bottle": bottle_parts,
    "bowl": bowl_parts,
    "hull": hull_parts,
}


def shape_parts(shape: Shape) -> MeshParts:
    """Meshes of any registered shape, with an error listing the kinds that have builders."""
    builder = BUILDERS.get(shape.kind)
    if builder is None:
        raise ConfigError(f"no mesh builder for shape {shape.kind!r}", valid=sorted(BUILDERS))
    return builder(shape)
