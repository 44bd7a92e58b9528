"""Instance segmentation of table-top objects from one RGB-D frame, without learned weights.

The frame is back-projected (`pointcloud.backproject`); the table plane is the known table
height or a RANSAC fit (`table_plane`); whatever stands above the table's footprint is
split into instances where neighbouring pixels are not one surface: a depth jump, a concave
crease (two surfaces meeting in a valley, as an object standing on or against another), or
a change of hue or saturation (which shading leaves alone, unlike lightness: a box's lit
top and shaded side are one colour), or, between grey, white or black pixels, a lightness
step where both surfaces face the same way (a white box's shaded side is as dark as a grey
box's lit top, so lightness tells objects apart only where the shading is the same).
Connected components of the remaining pixels are the instances; a cut pixel joins the
nearest instance when its depth continues that instance's surface, specks are dropped.

An open mug or bowl seen from above splits at its rim into inside and outside (the rim is
a depth jump, as an object standing behind another); `_cavity_pairs` finds the pairs to
join again: a segment is the inside of its main neighbour when it lies behind it at their
border, has its hue and saturation (not its lightness: the inside is in shade), reaches
the same top height (the far rim) and lies, seen from above, within the circle of the
neighbour's rim (an object standing behind another lies beyond it).

Known limits: two touching objects of one colour whose faces meet flush (no jump, no
crease) are one segment; so can be a white and a grey one side by side, where the pixels
along their border blend the two lightnesses into steps below `lightness_delta`.

Libraries: OpenCV for the image work it does in C (CIELAB conversion, connected components
with statistics, the table's convex hull and filled polygon); scipy's
`distance_transform_edt` for handing cut pixels to the nearest instance in one pass; numpy
for the point and normal arithmetic. scikit-image would add nothing OpenCV lacks here and
is not installed; Open3D's plane fit and clustering work on unorganised clouds and would
lose the image neighbourhood the cuts rely on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage

from protocol.errors import InvalidRequest
from services.perception.pointcloud import backproject, organized_normals
from services.perception.table_plane import TableConfig, TablePlane, fit_frame, footprint


@dataclass(frozen=True)
class ClassicalConfig:
    """Settings of the classical segmentation.

    Attributes:
        max_depth_m: returns beyond this are background [m].
        min_height_m: object points stand at least this high above the table [m].
        max_height_m: nothing higher above the table is an object (a passing arm) [m].
        jump_m: neighbours farther apart in depth than `jump_m + jump_ratio * depth` are
            on different surfaces [m].
        jump_ratio: the depth-proportional part of the jump threshold [-].
        crease_deg: normals this far apart across `step_px` pixels make a crease [deg].
        step_px: the pixel distance over which creases and colour changes are measured.
        hue_deg: colourful neighbours whose CIELAB hues differ by more differ [deg].
        min_saturation: below this chroma / lightness a pixel has no reliable hue [-].
        saturation_ratio: neighbours whose saturations differ by more than this share of
            the larger differ (a pale object beside a vivid one) [-].
        lightness_delta: grey neighbours facing the same way (normals less than
            `crease_deg` apart) this far apart in CIELAB lightness differ [-]. Chosen on
            data/unfiltered (other seeds) and the known scenes of the tests.
        grow_px: cut pixels at most this far from an instance join it [px].
        min_pixels: instances with fewer pixels (in a 640x480 image; scaled with the
            image area) are specks and dropped.
        cavity_ring_px: the band around a segment where its neighbours are looked for [px].
        cavity_share: the main neighbour holds at least this share of the object pixels
            in that band, for the segment to be its inside [-].
        cavity_rim_m: the inside's top and the neighbour's top differ by at most this [m].
        cavity_rim_band_m: the neighbour's points this close to its top are its rim [m].
        cavity_max_radius_m: a rim wider than this is no container's [m].
        cavity_fit_m: the rim's points lie this close to their fitted circle (median) [m].
        cavity_margin_m: the rim's circle grown by this for the inside's points [m] (a
            flared wall's rim band fits a circle a little inside the rim).
        cavity_inside: at least this share of the inside's points lie within the rim's
            circle seen from above [-]. The cavity thresholds were chosen on
            data/unfiltered (other seeds) and the known scenes of the tests, not on
            data/scenes.
        table: how the table plane is fitted when its height is not given.
    """

    max_depth_m: float = 3.0
    min_height_m: float = 0.006
    max_height_m: float = 0.5
    jump_m: float = 0.01
    jump_ratio: float = 0.01
    crease_deg: float = 30.0
    step_px: int = 2
    hue_deg: float = 20.0
    min_saturation: float = 0.25
    saturation_ratio: float = 0.5
    lightness_delta: float = 20.0
    grow_px: float = 4.0
    min_pixels: int = 60
    cavity_ring_px: int = 3
    cavity_share: float = 0.4
    cavity_rim_m: float = 0.015
    cavity_rim_band_m: float = 0.01
    cavity_max_radius_m: float = 0.15
    cavity_fit_m: float = 0.004
    cavity_margin_m: float = 0.01
    cavity_inside: float = 0.8
    table: TableConfig = field(default_factory=TableConfig)

    def __post_init__(self) -> None:
        if (
            self.max_depth_m <= 0
            or self.min_height_m < 0
            or self.max_height_m <= self.min_height_m
            or not 0 < self.crease_deg < 180
            or self.step_px < 1
            or self.min_pixels < 1
        ):
            raise InvalidRequest("ClassicalConfig values out of range", config=repr(self))


def _rays(K: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """HxWx3 camera-frame rays with z = 1: a pixel's point is its ray times its depth."""
    return backproject(np.ones(shape, np.float32), K)


def _mark(cut: np.ndarray, flags: np.ndarray, axis: int, step: int) -> None:
    """Set both pixels of every flagged pair (i, i + step along `axis`) in `cut`."""
    if axis == 1:
        cut[:, :-step] |= flags
        cut[:, step:] |= flags
    else:
        cut[:-step, :] |= flags
        cut[step:, :] |= flags


def _pairs(step: int, axis: int) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
    """Index pairs (i, i + step) along `axis` of an image."""
    if axis == 1:
        return (slice(None), slice(None, -step)), (slice(None), slice(step, None))
    return (slice(None, -step), slice(None)), (slice(step, None), slice(None))


def _colour_features(rgb: np.ndarray) -> np.ndarray:
    """HxWx4 (cos hue, sin hue, saturation, lightness) from CIELAB; shading under white light
    scales lightness and chroma together, so hue and saturation (chroma / lightness) stay."""
    lab = cv2.cvtColor(np.ascontiguousarray(rgb, np.float32) / 255.0, cv2.COLOR_RGB2Lab)
    L, a, b = lab[..., 0], lab[..., 1], lab[..., 2]
    chroma = np.hypot(a, b)
    hue = np.stack([a, b], axis=-1) / np.maximum(chroma, 1e-6)[..., None]
    return np.concatenate([hue, (chroma / np.maximum(L, 5.0))[..., None], L[..., None]], -1)


def _colour_edges(
    f1: np.ndarray, f2: np.ndarray, c: ClassicalConfig, facing: np.ndarray | bool = True
) -> np.ndarray:
    """Pairs of pixels of different colour: hue apart where both are colourful, one much
    less saturated than the other, or both grey and far apart in lightness where `facing`
    (their surfaces face the same way, so that shading cannot make the difference)."""
    s1, s2 = f1[..., 2], f2[..., 2]
    colourful = np.minimum(s1, s2) > c.min_saturation
    hue_apart = np.einsum("ijk,ijk->ij", f1[..., :2], f2[..., :2]) < np.cos(np.deg2rad(c.hue_deg))
    paler = np.abs(s1 - s2) > c.saturation_ratio * np.maximum(s1, s2)
    grey = (
        (np.maximum(s1, s2) <= c.min_saturation)
        & (np.abs(f1[..., 3] - f2[..., 3]) > c.lightness_delta)
        & facing
    )
    return (colourful & hue_apart) | (paler & (np.maximum(s1, s2) > c.min_saturation)) | grey


def _cuts(
    depth: np.ndarray, points_cam: np.ndarray, normals_cam: np.ndarray, colour: np.ndarray,
    config: ClassicalConfig,
) -> np.ndarray:  # fmt: skip
    """Pixels on a depth jump, a concave crease, or a colour edge."""
    cut = np.zeros(depth.shape, bool)
    s = config.step_px
    cos_crease = np.float32(np.cos(np.deg2rad(config.crease_deg)))
    for axis in (0, 1):
        lo, hi = _pairs(1, axis)
        jump = np.abs(depth[hi] - depth[lo]) > config.jump_m + config.jump_ratio * depth[lo]
        _mark(cut, jump, axis, 1)
        lo, hi = _pairs(s, axis)
        n1, n2 = normals_cam[lo], normals_cam[hi]
        bent = np.einsum("ijk,ijk->ij", n1, n2) < cos_crease
        # Surfaces meeting in a valley have converging normals: (n1 - n2) . (p1 - p2) < 0.
        bend = np.einsum("ijk,ijk->ij", n1 - n2, points_cam[lo] - points_cam[hi])
        _mark(cut, bent & (bend < 0), axis, s)
        _mark(cut, _colour_edges(colour[lo], colour[hi], config, ~bent), axis, s)
    return cut


def _instances(
    fg: np.ndarray, cut: np.ndarray, depth: np.ndarray, min_px: int, c: ClassicalConfig
) -> np.ndarray:
    """Connected components of `fg & ~cut` of at least `min_px`, grown over nearby `fg`.

    A pixel joins the instance of its nearest seed pixel within `grow_px` only if its depth
    is within one depth jump of that seed's: a sliver of an object seen behind another
    (all cut) is dropped, not given to the object in front, whose lift would then carry a
    piece of the surface behind it.
    """
    count, parts, stats, _ = cv2.connectedComponentsWithStats(
        (fg & ~cut).astype(np.uint8), connectivity=8
    )
    big = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= min_px)
    big = big[big > 0]
    seeds = np.zeros(count, np.int32)
    seeds[big] = np.arange(1, len(big) + 1, dtype=np.int32)
    labels = seeds[parts]
    if len(big) == 0:
        return labels
    dist, (iv, iu) = ndimage.distance_transform_edt(labels == 0, return_indices=True)
    near = depth[iv, iu]
    same_surface = np.abs(depth - near) <= c.jump_m + c.jump_ratio * near
    grown = np.where(fg & (dist <= c.grow_px) & same_surface, labels[iv, iu], 0)
    sizes = np.bincount(grown.ravel(), minlength=len(big) + 1)
    keep = sizes >= min_px
    keep[0] = False
    return np.where(keep, np.cumsum(keep), 0).astype(np.int32)[grown]


def _within_rim(points_xy: np.ndarray, rim_xy: np.ndarray, c: ClassicalConfig) -> bool:
    """Whether `rim_xy` (a container's rim seen from above, any arc of it) lies on a circle
    of a container's size, with `cavity_inside` of `points_xy` [m] within it."""
    if len(rim_xy) < 10 or len(points_xy) == 0:
        return False
    x, y = rim_xy[:, 0].astype(np.float64), rim_xy[:, 1].astype(np.float64)
    # Least-squares circle (Kasa): x^2 + y^2 = 2 cx x + 2 cy y + (R^2 - cx^2 - cy^2).
    design = np.column_stack([x, y, np.ones_like(x)])
    (p, q, k), *_ = np.linalg.lstsq(design, x * x + y * y, rcond=None)
    cx, cy = p / 2.0, q / 2.0
    radius = math.sqrt(max(k + cx * cx + cy * cy, 0.0))
    if radius > c.cavity_max_radius_m:
        return False
    if np.median(np.abs(np.hypot(x - cx, y - cy) - radius)) > c.cavity_fit_m:
        return False
    d = np.hypot(points_xy[:, 0] - cx, points_xy[:, 1] - cy)
    return bool(np.mean(d <= radius + c.cavity_margin_m) >= c.cavity_inside)


def _cavity_pairs(
    labels: np.ndarray, depth: np.ndarray, height: np.ndarray, xy: np.ndarray,
    colour: np.ndarray, c: ClassicalConfig,
) -> list[tuple[int, int]]:  # fmt: skip
    """(inside, container) pairs: segments that are the inside of their main neighbour (an
    open mug's or bowl's, see the module's docstring).

    Args:
        labels: HxW instances 1..N (0 = none).
        depth: HxW depth [m]. height: HxW height above the table [m]. xy: HxWx2 world
            x, y [m]. colour: HxWx4 `_colour_features`.
        c: thresholds.
    """
    n = int(labels.max())
    pairs: list[tuple[int, int]] = []
    if n < 2:
        return pairs
    r = c.cavity_ring_px
    kernel = np.ones((2 * r + 1, 2 * r + 1), np.uint8)
    boxes = ndimage.find_objects(labels)
    masks = [labels == i for i in range(n + 1)]
    tops = [float(np.percentile(height[mk], 98)) if mk.any() else 0.0 for mk in masks]
    for a in range(1, n + 1):
        box = boxes[a - 1]
        if box is None:
            continue
        sl = tuple(slice(max(b.start - r, 0), b.stop + r) for b in box)
        sub, inside = labels[sl], masks[a][sl]
        ring = cv2.dilate(inside.astype(np.uint8), kernel).astype(bool) & ~inside
        around = sub[ring]
        around = around[around > 0]
        if len(around) == 0:
            continue
        ids, counts = np.unique(around, return_counts=True)
        b = int(ids[np.argmax(counts)])
        if counts.max() < c.cavity_share * len(around) or abs(tops[a] - tops[b]) > c.cavity_rim_m:
            continue
        rim = ring & (sub == b)  # the neighbour's pixels along the border
        near = inside & cv2.dilate(rim.astype(np.uint8), kernel).astype(bool)
        if np.median(depth[sl][near]) <= np.median(depth[sl][rim]):
            continue  # in front of the neighbour (standing on it): not its inside
        fa, fb = np.median(colour[masks[a]], axis=0), np.median(colour[masks[b]], axis=0)
        for f in (fa, fb):
            f[:2] /= max(float(np.hypot(f[0], f[1])), 1e-6)
        if _colour_edges(fa[None, None], fb[None, None], c, facing=False)[0, 0]:
            continue
        rim_xy = xy[masks[b] & (height > tops[b] - c.cavity_rim_band_m)]
        if _within_rim(xy[masks[a]], rim_xy, c):
            pairs.append((a, b))
    return pairs


def _merged(labels: np.ndarray, pairs: list[tuple[int, int]]) -> np.ndarray:
    """`labels` with each pair's two segments joined (transitively), renumbered 1..N by
    first pixel in row-major order."""
    n = int(labels.max())
    parent = np.arange(n + 1)

    def root(i: int) -> int:
        while parent[i] != i:
            i = int(parent[i])
        return i

    for a, b in pairs:
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    parent = np.array([root(i) for i in range(n + 1)])
    merged = parent[labels]
    _, first = np.unique(merged.ravel(), return_index=True)
    order = np.unique(merged.ravel())[np.argsort(first)]
    order = order[order > 0]
    renumber = np.zeros(n + 1, np.int32)
    renumber[order] = np.arange(1, len(order) + 1, dtype=np.int32)
    return renumber[merged]


def segment(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    table_z_m: float | None = None,
    config: ClassicalConfig | None = None,
) -> np.ndarray:
    """Instance labels of the objects standing on the table in one RGB-D frame.

    Args:
        rgb: HxWx3 uint8 colour image.
        depth_m: HxW depth along the optical axis [m]; 0 or beyond `max_depth_m` = none.
        K: 3x3 pinhole intrinsics [px].
        T_world_camera: 4x4 pose of the OpenCV camera frame in the world (z up) [m].
        table_z_m: height of a horizontal table top in the world [m]; None fits the plane.
        config: thresholds; the defaults suit the simulator's 640x480 camera.

    Returns:
        HxW int32 labels: 0 = table, background and anything not on the table; instances
        numbered 1..N in row-major order of their first pixel.

    Raises:
        InvalidRequest: the images differ in size, or no table is in view.
    """
    c = config or ClassicalConfig()
    h, w = depth_m.shape
    if rgb.shape[:2] != (h, w):
        raise InvalidRequest(
            "rgb and depth differ in size", rgb_shape=rgb.shape, depth_shape=depth_m.shape
        )
    valid = (depth_m > 0) & (depth_m < c.max_depth_m)
    depth = np.where(valid, depth_m, 0.0).astype(np.float32)
    rays = _rays(K, (h, w))
    R, t = T_world_camera[:3, :3].astype(np.float32), T_world_camera[:3, 3].astype(np.float32)
    if table_z_m is None:
        plane = fit_frame(depth, valid, rays, K, T_world_camera, c.table)
    else:
        plane = TablePlane(np.array([0.0, 0.0, 1.0]), float(table_z_m))
    n_cam = (R.T @ plane.normal.astype(np.float32)).astype(np.float32)
    height = depth * np.einsum("ijk,k->ij", rays, n_cam) + np.float32(
        plane.normal @ t - plane.offset_m
    )
    inside = footprint(valid & (np.abs(height) < c.table.tolerance_m))
    above = valid & (height > c.min_height_m) & (height < c.max_height_m)
    # Keep a point above the table if its foot on the plane projects into the footprint.
    v, u = np.nonzero(above)
    foot = rays[v, u] * depth[v, u, None] - height[v, u, None] * n_cam
    z = np.maximum(foot[:, 2], 1e-6)
    fu = np.rint(K[0, 0] * foot[:, 0] / z + K[0, 2]).astype(np.int64)
    fv = np.rint(K[1, 1] * foot[:, 1] / z + K[1, 2]).astype(np.int64)
    ok = (foot[:, 2] > 0) & (fu >= 0) & (fu < w) & (fv >= 0) & (fv < h)
    ok[ok] = inside[fv[ok], fu[ok]] > 0
    labels = np.zeros((h, w), np.int32)
    if not ok.any():
        return labels
    v, u = v[ok], u[ok]
    m = c.step_px + 2  # the crop's margin keeps every pair and normal of the objects
    crop = (
        slice(max(v.min() - m, 0), v.max() + m + 1),
        slice(max(u.min() - m, 0), u.max() + m + 1),
    )
    fg = np.zeros((h, w), bool)
    fg[v, u] = True
    pts_cam = rays[crop] * depth[crop][..., None]
    colour = _colour_features(rgb[crop])
    normals = organized_normals(pts_cam)
    cut = _cuts(depth[crop], pts_cam, normals, colour, c)
    min_px = max(1, round(c.min_pixels * h * w / (640 * 480)))
    parts = _instances(fg[crop], cut, depth[crop], min_px, c)
    xy = (pts_cam @ R[:2].T + t[:2]).astype(np.float32)
    pairs = _cavity_pairs(parts, depth[crop], height[crop], xy, colour, c)
    labels[crop] = _merged(parts, pairs)
    return labels
