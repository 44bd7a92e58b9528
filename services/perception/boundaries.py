"""Shared mask boundaries of adjacent objects: the evidence DG-SELECT's "behind" and "below" use.

The paper dilates every object mask and calls two objects adjacent when their dilated masks
intersect; along the shared boundary it compares mean depths ("behind") and, on the lower
object's side, counts points close to the other object, facing up and below its nearest point
("below"). Here each side of a boundary is the pixels of one object's mask that the other's
dilated mask covers, with those per-pixel quantities, so the task planner applies the paper's
thresholds itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from protocol.errors import ConfigError, InvalidRequest
from protocol.messages.volume import Boundary, BoundarySide


@dataclass(frozen=True)
class BoundaryConfig:
    """Mask-boundary extraction settings.

    Attributes:
        dilation_px: radius of the square dilation of each mask [px].
        max_jump_m: a neighbour whose depth differs by more than this lies on another
            surface and is not used for the normal [m].
        max_depth_m: returns beyond this count as no return [m].
    """

    # The paper dilates the masks but gives no radius; 4 px is torc's choice: about 1 cm at
    # the 1-1.5 m from the camera to the table, bridging the few-pixel gaps a real segmenter
    # leaves between touching objects without joining objects a finger's width apart.
    dilation_px: int = 4
    # 1 cm: a one-pixel step (3.3 mm at 1.5 m) on a smooth surface stays under it up to ~70 deg
    # incidence; the step from a mug's handle to its body, say, is larger.
    max_jump_m: float = 0.01
    # As CloudConfig.max_depth_m: the floor behind the table is ~2 m away, the sky > 10 m.
    max_depth_m: float = 3.0

    def __post_init__(self) -> None:
        if self.dilation_px < 1 or self.max_jump_m <= 0 or self.max_depth_m <= 0:
            raise ConfigError("BoundaryConfig values out of range", config=repr(self))


@dataclass(frozen=True)
class _Frame:
    """One frame's images and camera, shared by the per-pair helpers."""

    depth_m: np.ndarray  # (H, W) [m]
    labels: np.ndarray  # (H, W) object ids, >= 0
    valid: np.ndarray  # (H, W) bool: the depth is a return
    K: np.ndarray  # (3, 3) [px]
    T_world_camera: np.ndarray  # (4, 4) [m]

    def camera(self, vs: np.ndarray, us: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) [m] of pixels (vs, us)."""
        z = self.depth_m[vs, us].astype(np.float64)
        x = (us - self.K[0, 2]) / self.K[0, 0] * z
        y = (vs - self.K[1, 2]) / self.K[1, 1] * z
        return np.stack([x, y, z], axis=1)

    def world(self, vs: np.ndarray, us: np.ndarray) -> np.ndarray:
        """World-frame points (N, 3) [m] of pixels (vs, us)."""
        T = self.T_world_camera
        return self.camera(vs, us) @ T[:3, :3].T + T[:3, 3]


def mask_boundaries(
    depth_m: np.ndarray,
    labels: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    config: BoundaryConfig | None = None,
) -> list[Boundary]:
    """The boundary of every pair of objects whose dilated masks intersect, sorted by (a, b).

    A pair whose sides hold no valid-depth pixel (masks more than `dilation_px` apart, or
    no depth there) has no boundary to compare and is left out.

    Args:
        depth_m: (H, W) depth along the optical axis [m]; 0 or beyond `max_depth_m` = none.
        labels: (H, W) int object ids, 0 = background.
        K: (3, 3) pinhole intrinsics [px].
        T_world_camera: (4, 4) pose of the OpenCV camera frame in the world [m].
        config: settings; defaults to `BoundaryConfig()`.

    Raises:
        InvalidRequest: depth and labels are not (H, W) images of one size.
    """
    config = config or BoundaryConfig()
    if depth_m.ndim != 2 or depth_m.shape != labels.shape:
        raise InvalidRequest(
            "depth and labels must be (H, W) images of one size",
            depth_shape=depth_m.shape,
            labels_shape=labels.shape,
        )
    labels = np.maximum(np.asarray(labels, np.int32), 0)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(depth_m) & (depth_m > 0) & (depth_m <= config.max_depth_m)
    frame = _Frame(depth_m, labels, valid, np.asarray(K, float), np.asarray(T_world_camera, float))
    r, (h, w) = config.dilation_px, labels.shape
    kernel = np.ones((2 * r + 1, 2 * r + 1), np.uint8)
    boxes, reach = {}, {}
    for oid, box in enumerate(ndimage.find_objects(labels), start=1):
        if box is None:
            continue
        boxes[oid] = box
        v0, v1 = max(box[0].start - r, 0), min(box[0].stop + r, h)
        u0, u1 = max(box[1].start - r, 0), min(box[1].stop + r, w)
        grown = cv2.dilate((labels[v0:v1, u0:u1] == oid).astype(np.uint8), kernel)
        reach[oid] = (v0, u0, grown.astype(bool))  # the dilated mask, placed at (v0, u0)
    pairs = []
    ids = sorted(boxes)
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            pixels_a = _covered(frame, a, boxes[a], reach[b])
            pixels_b = _covered(frame, b, boxes[b], reach[a])
            if pixels_a is not None and pixels_b is not None:
                pairs.append(((a, pixels_a, b), (b, pixels_b, a)))
    if not pairs:
        return []
    sides = [side for pair in pairs for side in pair]
    vs = np.concatenate([px[0] for _, px, _ in sides])
    us = np.concatenate([px[1] for _, px, _ in sides])
    owner = np.concatenate([np.full(len(px[0]), oid) for oid, px, _ in sides])
    normal_z = np.split(_normal_z(frame, owner, vs, us, config.max_jump_m), _ends(sides))
    trees: dict[int, tuple[cKDTree, np.ndarray]] = {}
    for oid in {other for _, _, other in sides}:
        mv, mu = np.nonzero((labels[boxes[oid]] == oid) & valid[boxes[oid]])
        points = frame.world(mv + boxes[oid][0].start, mu + boxes[oid][1].start)
        # Sliding-midpoint splits: 5-10x faster queries than median splits on surface points.
        trees[oid] = (cKDTree(points, balanced_tree=False, compact_nodes=False), points)
    out = [_side(frame, s, trees[s[2]], nz) for s, nz in zip(sides, normal_z, strict=True)]
    return [Boundary(a=out[k], b=out[k + 1]) for k in range(0, len(out), 2)]


def _ends(sides) -> np.ndarray:
    return np.cumsum([len(px[0]) for _, px, _ in sides])[:-1]


def _covered(frame: _Frame, oid: int, box, reach):
    """(rows, cols) of `oid`'s valid pixels under another object's dilated mask, or None."""
    v0, u0, grown = reach
    gv0, gu0 = max(box[0].start, v0), max(box[1].start, u0)
    gv1 = min(box[0].stop, v0 + grown.shape[0])
    gu1 = min(box[1].stop, u0 + grown.shape[1])
    if gv0 >= gv1 or gu0 >= gu1:
        return None
    window = (slice(gv0, gv1), slice(gu0, gu1))
    hit = (frame.labels[window] == oid) & frame.valid[window]
    hit &= grown[gv0 - v0 : gv1 - v0, gu0 - u0 : gu1 - u0]
    vs, us = np.nonzero(hit)
    return (vs + gv0, us + gu0) if len(vs) else None


def _side(frame: _Frame, side, other, normal_z: np.ndarray) -> BoundarySide:
    """One object's side: mean depth, and gap and dz to the other object's nearest point."""
    oid, (vs, us), _ = side
    tree, other_points = other
    world = frame.world(vs, us)
    gap, nearest = tree.query(world)
    return BoundarySide(
        object_id=int(oid),
        pixel_count=len(vs),
        mean_depth_m=float(frame.depth_m[vs, us].mean()),
        normal_z=normal_z,
        gap_m=gap.astype(np.float32),
        dz_m=(world[:, 2] - other_points[nearest, 2]).astype(np.float32),
    )


def _normal_z(frame: _Frame, owner, vs, us, max_jump_m: float) -> np.ndarray:
    """World z of the unit normal (facing the camera) at pixels (vs, us) of objects `owner`.

    Tangents are central differences where both neighbours lie on the same surface (same
    label, valid depth, a step under `max_jump_m`) and one-sided differences where only one
    does, so a boundary pixel's normal comes from its own object's side of the edge; a pixel
    with no usable neighbour along its row or its column gets normal_z = 0 (no normal).
    """
    h, w = frame.labels.shape
    centre = frame.camera(vs, us)
    tangents = []
    for dv, du in ((0, 1), (1, 0)):
        ends = []
        for sign in (1, -1):
            nv, nu = vs + sign * dv, us + sign * du
            inside = (nv >= 0) & (nv < h) & (nu >= 0) & (nu < w)
            nv, nu = np.clip(nv, 0, h - 1), np.clip(nu, 0, w - 1)
            same = inside & (frame.labels[nv, nu] == owner) & frame.valid[nv, nu]
            same &= np.abs(frame.depth_m[nv, nu] - frame.depth_m[vs, us]) < max_jump_m
            ends.append((np.where(same[:, None], frame.camera(nv, nu), centre), same))
        (p_plus, ok_plus), (p_minus, ok_minus) = ends
        tangents.append((p_plus - p_minus, ok_plus | ok_minus))
    (t_u, ok_u), (t_v, ok_v) = tangents
    n = np.cross(t_u, t_v)
    norm = np.linalg.norm(n, axis=1)
    good = ok_u & ok_v & (norm > 1e-12)
    n = n / np.where(good, norm, 1.0)[:, None]
    n *= np.where(np.sum(n * centre, axis=1) > 0, -1.0, 1.0)[:, None]  # face the camera
    return np.where(good, n @ frame.T_world_camera[2, :3], 0.0).astype(np.float32)
