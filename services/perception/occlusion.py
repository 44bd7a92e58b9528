"""The occlusion volume: a workspace voxel grid fused from the depth frames of one fixed camera.

Each frame classifies the voxels as TSDF integration does (project the voxel into the image,
compare its camera depth with the measured depth), but the depth it compares with is `d`, the
nearest valid surface over the voxel's footprint: the square of pixels its edge spans at its
depth (3 to 7 px for 1 cm voxels at 0.6 to 1.6 m). With `z` the voxel centre's camera depth
and `b` the surface band:

- a back-projected pixel lies inside the voxel, or `|d - z| <= b`: occupied;
- `d > z + b`: free, every ray through the footprint meets its surface beyond the voxel;
- `d < z - b`: occluded; its occluder set holds every object whose own nearest surface over
  the footprint is in front (`d_l < z - b`), so a voxel behind the seam of two silhouettes
  gets both; a voxel hidden only by the background (table, bin, robot) gets the empty set;
- otherwise, when the centre falls outside the image or the footprint has no valid depth:
  unknown.

Frames from the same viewpoint fuse as the paper's modified TSDF: what a new frame sees (free,
occupied) replaces the old state; a voxel the new frame finds occluded takes that frame's
occluder set, so a removed object leaves every set, unless it was seen free before, then it
stays free; a voxel the new frame does not observe keeps its state. Occupied then occluded
becomes occluded: the surface once seen there is now hidden and may have moved.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from protocol.errors import ConfigError, InvalidRequest
from protocol.messages.volume import FREE, OCCLUDED, OCCUPIED, UNKNOWN, OcclusionVolume


@dataclass(frozen=True)
class VolumeConfig:
    """Workspace voxel grid and the depth tolerance of the classification.

    Attributes:
        lower_m: world-frame lower corner of the workspace box [m].
        upper_m: world-frame upper corner [m]; the grid covers it in whole voxels.
        voxel_m: voxel edge [m].
        surface_band_m: a voxel whose footprint's nearest surface lies within this of its
            centre, along the optical axis, is occupied [m].
        max_depth_m: returns beyond this count as no return [m].
    """

    # Every torc scene's table top (centre (0.6, 0, 0), 0.7 x 0.9 m, top at z = 0) up to
    # 0.4 m, above the tallest scene object.
    lower_m: tuple[float, float, float] = (0.25, -0.45, 0.0)
    upper_m: tuple[float, float, float] = (0.95, 0.45, 0.40)
    # 1 cm: several voxels across the smallest scene object (a 7 cm mug); 252k voxels keep a
    # frame under 50 ms.
    voxel_m: float = 0.01
    # Half a voxel plus 1 mm of depth error: a surface crossing the voxel's middle lies within
    # it. Wider bands thicken every surface; narrower ones open holes, which fuse as free.
    surface_band_m: float = 0.006
    # As CloudConfig.max_depth_m: the floor behind the table is ~2 m away, the sky > 10 m.
    max_depth_m: float = 3.0

    def __post_init__(self) -> None:
        sizes = (len(self.lower_m), len(self.upper_m))
        if sizes != (3, 3) or np.any(np.subtract(self.upper_m, self.lower_m) <= 0):
            raise ConfigError(
                "VolumeConfig needs upper_m > lower_m on x, y and z",
                lower_m=self.lower_m,
                upper_m=self.upper_m,
            )
        if self.voxel_m <= 0 or self.surface_band_m <= 0 or self.max_depth_m <= 0:
            raise ConfigError("VolumeConfig lengths must be > 0", config=repr(self))

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxel counts along world x, y, z."""
        n = np.ceil(np.subtract(self.upper_m, self.lower_m) / self.voxel_m - 1e-6).astype(int)
        return int(n[0]), int(n[1]), int(n[2])


@dataclass(frozen=True)
class _View:
    """Where the grid's voxels fall in one camera's image; voxels sorted by footprint side."""

    key: bytes  # K, T_world_camera and image size this view was computed for
    voxels: np.ndarray  # flat index of each voxel whose centre projects into the image
    pixels: np.ndarray  # flat pixel index of that projection
    u: np.ndarray  # its pixel column
    v: np.ndarray  # its pixel row
    depth_m: np.ndarray  # camera z of the voxel centre [m]
    bins: tuple[tuple[int, int, int], ...]  # (footprint side [px], start, stop) in the above
    rays: np.ndarray  # (3, H*W) world-frame offset of each pixel's point per metre [voxel/m]
    eye: np.ndarray  # camera centre in grid coordinates [voxel]


def _view_key(K: np.ndarray, T_world_camera: np.ndarray, hw: tuple[int, int]) -> bytes:
    return K.tobytes() + T_world_camera.tobytes() + np.asarray(hw, np.int64).tobytes()


def _project(config: VolumeConfig, centres_m: np.ndarray, K, T_world_camera, hw) -> _View:
    """Project the voxel centres (N, 3) [m] into an (H, W) image."""
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    p = (centres_m - t) @ R  # camera frame: R^T (c - t)
    z = p[:, 2]
    zs = np.where(z > 1e-6, z, 1.0)
    u = np.rint(K[0, 0] * p[:, 0] / zs + K[0, 2]).astype(np.int64)
    v = np.rint(K[1, 1] * p[:, 1] / zs + K[1, 2]).astype(np.int64)
    voxels = np.flatnonzero((z > 1e-6) & (u >= 0) & (u < hw[1]) & (v >= 0) & (v < hw[0]))
    edge_px = 0.5 * (K[0, 0] + K[1, 1]) * config.voxel_m / z[voxels]
    side = np.maximum(2 * np.rint((edge_px - 1) / 2) + 1, 1).astype(np.int64)  # nearest odd
    order = np.argsort(side, kind="stable")
    voxels, side = voxels[order], side[order]
    sides, starts = np.unique(side, return_index=True)
    stops = np.append(starts[1:], len(side))[: len(starts)]  # no bins: none in view
    pu, pv = np.meshgrid(np.arange(hw[1]), np.arange(hw[0]))
    ray = np.stack([(pu - K[0, 2]) / K[0, 0], (pv - K[1, 2]) / K[1, 1], np.ones(pu.shape)])
    return _View(
        key=_view_key(K, T_world_camera, hw),
        voxels=voxels,
        pixels=v[voxels] * hw[1] + u[voxels],
        u=u[voxels],
        v=v[voxels],
        depth_m=z[voxels].astype(np.float32),
        bins=tuple((int(k), int(a), int(b)) for k, a, b in zip(sides, starts, stops, strict=True)),
        rays=(R @ ray.reshape(3, -1) / config.voxel_m).astype(np.float32),
        eye=((t - np.asarray(config.lower_m)) / config.voxel_m).astype(np.float32),
    )


def _min_filter(image: np.ndarray, side_px: int) -> np.ndarray:
    """Minimum over the side x side square around each pixel (outside the image: +inf)."""
    if side_px <= 1:
        return image
    return cv2.erode(image, np.ones((side_px, side_px), np.uint8), borderValue=np.inf)


class OcclusionGrid:
    """The fused occlusion volume of one episode, seen by one camera (module docstring).

    The camera projection of the grid (~0.1 s) is computed on the first frame and kept for
    later frames from the same K, pose and image size, across `reset` too.

    Args:
        config: grid and tolerance; defaults to `VolumeConfig()`.

    Attributes:
        config: the grid and tolerance.
        frames: frames integrated since construction or the last `reset`.
    """

    def __init__(self, config: VolumeConfig | None = None) -> None:
        self.config = config or VolumeConfig()
        axes = [
            lo + (np.arange(n) + 0.5) * self.config.voxel_m
            for lo, n in zip(self.config.lower_m, self.config.shape, strict=True)
        ]
        grid = np.meshgrid(*axes, indexing="ij")  # C order = the message's flat index
        self._centres_m = np.stack([g.reshape(-1) for g in grid], axis=1)
        self._view: _View | None = None
        self.reset()

    def reset(self) -> None:
        """Forget every frame: all voxels unknown (the camera projection stays cached)."""
        n = len(self._centres_m)
        self._state = np.full(n, UNKNOWN, np.uint8)
        self._set_row = np.zeros(n, np.int32)  # row in `_sets` where occluded
        self._sets: list[tuple[int, ...]] = [()]
        self._rows: dict[tuple[int, ...], int] = {(): 0}
        self.frames = 0

    def integrate(
        self, depth_m: np.ndarray, labels: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray
    ) -> None:
        """Classify the voxels in one frame and fuse them into the volume.

        Args:
            depth_m: (H, W) depth along the optical axis [m]; 0, non-finite or beyond
                `max_depth_m` = no return.
            labels: (H, W) int object ids, 0 = background (table, bin, robot, floor).
            K: (3, 3) pinhole intrinsics [px].
            T_world_camera: (4, 4) pose of the OpenCV camera frame in the world [m].

        Raises:
            InvalidRequest: the images differ in size, or K or T_world_camera has a bad shape.
        """
        depth_m, labels = np.asarray(depth_m), np.asarray(labels)
        K, T = np.asarray(K, np.float64), np.asarray(T_world_camera, np.float64)
        if depth_m.ndim != 2 or depth_m.shape != labels.shape or K.shape != (3, 3):
            raise InvalidRequest(
                "integrate needs (H, W) depth and labels of one size and a (3, 3) K",
                depth_shape=depth_m.shape,
                labels_shape=labels.shape,
                K_shape=K.shape,
            )
        if T.shape != (4, 4):
            raise InvalidRequest("T_world_camera must be (4, 4)", shape=T.shape)
        hw = (int(depth_m.shape[0]), int(depth_m.shape[1]))
        if self._view is None or self._view.key != _view_key(K, T, hw):
            self._view = _project(self.config, self._centres_m, K, T, hw)
        state, row, sets = self._classify(self._view, depth_m, labels.astype(np.int32))
        self._fuse(state, row, sets)
        self.frames += 1

    def _classify(self, view: _View, depth_m: np.ndarray, labels: np.ndarray):
        """One frame's voxel states, occluder-set rows and set table (row 0 = empty set)."""
        band = self.config.surface_band_m
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(depth_m) & (depth_m > 0) & (depth_m <= self.config.max_depth_m)
        near = np.where(valid, depth_m, np.inf).astype(np.float32)
        d = np.empty(len(view.voxels), np.float32)
        for side, a, b in view.bins:
            d[a:b] = _min_filter(near, side).reshape(-1)[view.pixels[a:b]]
        z = view.depth_m
        frame = np.full(len(d), OCCUPIED, np.uint8)
        frame[d > z + band] = FREE
        frame[d < z - band] = OCCLUDED
        frame[np.isinf(d)] = UNKNOWN
        state = np.full(len(self._centres_m), UNKNOWN, np.uint8)
        state[view.voxels] = frame
        state[self._surface_voxels(view, depth_m, valid)] = OCCUPIED
        # Only occluded voxels with an object's surface in front need the per-object look.
        occluded = np.flatnonzero(state[view.voxels] == OCCLUDED)
        near_object = np.where(labels > 0, near, np.inf).astype(np.float32)
        d_object = np.empty(len(occluded), np.float32)
        for side, a, b in view.bins:
            lo, hi = np.searchsorted(occluded, (a, b))
            nearest = _min_filter(near_object, side).reshape(-1)
            d_object[lo:hi] = nearest[view.pixels[occluded[lo:hi]]]
        hidden = occluded[d_object < z[occluded] - band]
        row = np.zeros(len(self._centres_m), np.int32)
        if len(hidden) == 0:
            return state, row, [()]
        which, ids = _occluders(view, hidden, labels, near, band)
        voxels, rows, sets = _set_table(which, ids)
        row[view.voxels[hidden[voxels]]] = rows
        return state, row, sets

    def _surface_voxels(self, view: _View, depth_m: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Flat indices of the voxels that hold a back-projected valid pixel."""
        d = depth_m.reshape(-1).astype(np.float32)
        inside = valid.reshape(-1).copy()
        ijk = []
        for axis, n in enumerate(self.config.shape):  # flat per-axis arrays: 5x faster than (N, 3)
            i = np.floor(d * view.rays[axis] + view.eye[axis])
            inside &= (i >= 0) & (i < n)
            ijk.append(i)
        _, ny, nz = self.config.shape
        return ((ijk[0][inside] * ny + ijk[1][inside]) * nz + ijk[2][inside]).astype(np.int64)

    def _fuse(self, state: np.ndarray, row: np.ndarray, sets: list[tuple[int, ...]]) -> None:
        """Merge one frame's classification into the episode's volume (module docstring)."""
        seen = (state == FREE) | (state == OCCUPIED)
        self._state[seen] = state[seen]
        hidden = (state == OCCLUDED) & (self._state != FREE)
        self._state[hidden] = OCCLUDED
        remap = np.array([self._row_of(s) for s in sets], np.int32)
        self._set_row[hidden] = remap[row[hidden]]

    def _row_of(self, ids: tuple[int, ...]) -> int:
        if ids not in self._rows:
            self._rows[ids] = len(self._sets)
            self._sets.append(ids)
        return self._rows[ids]

    def to_message(self) -> OcclusionVolume:
        """The fused volume as a wire message, with each object's region volume [m³]."""
        occluded = self._state == OCCLUDED
        used, compact = np.unique(self._set_row[occluded], return_inverse=True)
        set_index = np.zeros(len(self._state), np.int64)
        set_index[occluded] = compact
        return OcclusionVolume.from_dense(
            self.config.lower_m,
            self.config.voxel_m,
            self._state.reshape(self.config.shape),
            set_index.reshape(self.config.shape),
            [list(self._sets[r]) for r in used],
        )


def _occluders(view: _View, hidden: np.ndarray, labels: np.ndarray, near: np.ndarray, band):
    """(position in `hidden`, object id) for each object whose surface hides that voxel."""
    which, ids = [], []
    z, u, v = view.depth_m[hidden], view.u[hidden], view.v[hidden]
    h, w = labels.shape
    for oid, box in enumerate(ndimage.find_objects(np.maximum(labels, 0)), start=1):
        if box is None:
            continue
        for side, a, b in view.bins:
            lo, hi = np.searchsorted(hidden, (a, b))  # `hidden` is sorted, bins contiguous
            r = side // 2  # footprints reaching the object's box start r px outside it
            v0, v1 = max(box[0].start - r, 0), min(box[0].stop + r, h)
            u0, u1 = max(box[1].start - r, 0), min(box[1].stop + r, w)
            ub, vb = u[lo:hi], v[lo:hi]
            sel = lo + np.flatnonzero((ub >= u0) & (ub < u1) & (vb >= v0) & (vb < v1))
            if len(sel) == 0:
                continue
            own = np.where(labels[v0:v1, u0:u1] == oid, near[v0:v1, u0:u1], np.inf)
            d_own = _min_filter(own.astype(np.float32), side)[v[sel] - v0, u[sel] - u0]
            sel = sel[d_own < z[sel] - band]
            which.append(sel)
            ids.append(np.full(len(sel), oid, np.int64))
    if not which:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(which), np.concatenate(ids)


def _set_table(which: np.ndarray, ids: np.ndarray):
    """Group (voxel, id) pairs into sets: the voxels, their rows, the table (row 0 = ())."""
    if len(which) == 0:
        return which, np.zeros(0, np.int32), [()]
    order = np.lexsort((ids, which))
    which, ids = which[order], ids[order]
    first = np.flatnonzero(np.r_[True, which[1:] != which[:-1]])
    counts = np.diff(np.append(first, len(which)))
    group = np.repeat(np.arange(len(first)), counts)
    table = np.zeros((len(first), int(counts.max(initial=1))), np.int64)  # ids, 0-padded
    table[group, np.arange(len(which)) - first[group]] = ids
    order = np.lexsort(table.T[::-1])  # rows in lexicographic order; np.unique(axis=0) is slow
    ranked = table[order]
    fresh = np.r_[True, np.any(ranked[1:] != ranked[:-1], axis=1)]
    rows = np.empty(len(table), np.int32)
    rows[order] = np.cumsum(fresh)  # 1-based: row 0 is the empty set
    sets = [()] + [tuple(int(i) for i in r if i > 0) for r in ranked[fresh]]
    return which[first], rows, sets
